//! Robot logs (issue 15, section 3): MCAP files built here with the `mcap` crate's writer,
//! read through `vigil::mcap` and `vigil vista run --mcap` / `vigil cml run --mcap`, and the
//! Foxglove MCAP vigil writes, read back.
//!
//! The acceptance test writes the bundled stereo flight (assets/vista/flight_sign) into an
//! MCAP (left as sensor_msgs/Image with row padding, right as CompressedImage carrying the
//! PNG files, CameraInfo beside each, Odometry built here from the pose file's heading) and
//! checks that `vista run --mcap` writes the same obstacles.csv and eval.csv as the folder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use vigil::image::Gray8;
use vigil::mcap::ros::{CameraInfo, CompressedImage, Header, Image, Odometry};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vigil-tests-mcap-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn vigil(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(args)
        .output()
        .expect("run vigil")
}

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

const BASE_NS: i64 = 1_700_000_000_000_000_000;

/// ROS 2 message definitions for the schema records (`ros2msg`).
fn msg_def(schema: &str) -> &'static str {
    match schema {
        "sensor_msgs/msg/Image" => {
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n"
        }
        "sensor_msgs/msg/CompressedImage" => "std_msgs/Header header\nstring format\nuint8[] data\n",
        "sensor_msgs/msg/CameraInfo" => {
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n"
        }
        "nav_msgs/msg/Odometry" => {
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
        }
        _ => "",
    }
}

/// A log under construction: messages (topic, schema, encoding, log time, bytes).
#[derive(Default)]
struct Log {
    msgs: Vec<(String, String, String, u64, Vec<u8>)>,
    compression: Option<mcap::Compression>,
}

impl Log {
    fn add(&mut self, topic: &str, schema: &str, ns: i64, data: Vec<u8>) {
        self.add_enc(topic, schema, "cdr", ns, data);
    }

    fn add_enc(&mut self, topic: &str, schema: &str, enc: &str, ns: i64, data: Vec<u8>) {
        self.msgs
            .push((topic.into(), schema.into(), enc.into(), ns as u64, data));
    }

    fn write(&self, path: &Path) {
        let mut msgs: Vec<&(String, String, String, u64, Vec<u8>)> = self.msgs.iter().collect();
        msgs.sort_by_key(|m| m.3);
        let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(self.compression)
            .profile("ros2")
            .create(f)
            .unwrap();
        let mut chans: BTreeMap<String, u16> = BTreeMap::new();
        let mut schemas: BTreeMap<String, u16> = BTreeMap::new();
        for (seq, (topic, schema, enc, t, data)) in msgs.into_iter().enumerate() {
            let sid = match schemas.get(schema) {
                Some(&s) => s,
                None => {
                    let s = w
                        .add_schema(schema, "ros2msg", msg_def(schema).as_bytes())
                        .unwrap();
                    schemas.insert(schema.clone(), s);
                    s
                }
            };
            let cid = match chans.get(topic) {
                Some(&c) => c,
                None => {
                    let c = w.add_channel(sid, topic, enc, &BTreeMap::new()).unwrap();
                    chans.insert(topic.clone(), c);
                    c
                }
            };
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: cid,
                    sequence: seq as u32,
                    log_time: *t,
                    publish_time: *t,
                },
                data,
            )
            .unwrap();
        }
        w.finish().unwrap();
    }
}

fn hdr(ns: i64, frame: &str) -> Header {
    Header {
        stamp_ns: ns,
        frame_id: frame.into(),
    }
}

/// A mono8 Image message with `pad` bytes of row padding (filled with 0xAB).
fn mono8(ns: i64, g: &Gray8, pad: usize) -> Vec<u8> {
    let step = g.width + pad;
    let mut data = Vec::with_capacity(step * g.height);
    for row in g.data.chunks(g.width) {
        data.extend_from_slice(row);
        data.extend(std::iter::repeat_n(0xAB, pad));
    }
    Image {
        header: hdr(ns, "left_camera"),
        height: g.height as u32,
        width: g.width as u32,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: step as u32,
        data: &data,
    }
    .encode()
}

fn compressed(ns: i64, format: &str, bytes: &[u8]) -> Vec<u8> {
    CompressedImage {
        header: hdr(ns, "right_camera"),
        format: format.into(),
        data: bytes,
    }
    .encode()
}

/// Odometry of a level camera looking along compass `heading_deg` (REP 103 body axes,
/// x forward): a yaw of 90° − heading about z, computed here independently of vigil.
fn level_odometry(ns: i64, position: [f64; 3], heading_deg: f64) -> Vec<u8> {
    let yaw = (90.0 - heading_deg).to_radians();
    let q = [0.0, 0.0, (0.5 * yaw).sin(), (0.5 * yaw).cos()];
    Odometry::at(ns, "odom", position, q).encode()
}

struct Pose {
    t: f64,
    pos: [f64; 3],
    hpr: [f64; 3],
}

fn read_poses(p: &Path) -> Vec<Pose> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "frame,t,x,y,z,heading_deg,pitch_deg,roll_deg"
    );
    lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            Pose {
                t: v[1],
                pos: [v[2], v[3], v[4]],
                hpr: [v[5], v[6], v[7]],
            }
        })
        .collect()
}

/// The bundled flight as a ROS 2 log; returns the number of frames.
fn write_flight_log(path: &Path) -> usize {
    let dir = assets().join("vista/flight_sign");
    let calib = vigil::stereo::Calibration::load(dir.join("calib.toml")).unwrap();
    let poses = read_poses(&dir.join("poses.csv"));
    let mut log = Log::default();
    let (w, h) = (calib.width as u32, calib.height as u32);
    let c = &calib.left;
    assert_eq!(calib.T[1..], [0.0, 0.0]);
    let li = CameraInfo::pinhole(w, h, c.fx, c.cx, c.cy, 0.0);
    let ri = CameraInfo::pinhole(w, h, c.fx, c.cx, c.cy, c.fx * calib.T[0]);
    for (k, p) in poses.iter().enumerate() {
        // The odometry formula above holds for level flight only.
        assert_eq!(p.hpr[1..], [0.0, 0.0], "frame {k} is not level");
        let ns = BASE_NS + (p.t * 1e9).round() as i64;
        let l = Gray8::load(dir.join(format!("left/{k:06}.png"))).unwrap();
        log.add(
            "/stereo/left/image_raw",
            "sensor_msgs/msg/Image",
            ns,
            mono8(ns, &l, 3),
        );
        // The right camera lags by 1.5 ms (within the 5 ms default tolerance).
        let rns = ns + 1_500_000;
        let png = std::fs::read(dir.join(format!("right/{k:06}.png"))).unwrap();
        log.add(
            "/stereo/right/image_raw",
            "sensor_msgs/msg/CompressedImage",
            rns,
            compressed(rns, "mono8; png compressed", &png),
        );
        log.add(
            "/odom",
            "nav_msgs/msg/Odometry",
            ns,
            level_odometry(ns, p.pos, p.hpr[0]),
        );
        if k == 0 {
            let mut li = li.clone();
            li.header = hdr(ns, "left_camera");
            let mut ri = ri.clone();
            ri.header = hdr(rns, "right_camera");
            log.add(
                "/stereo/left/camera_info",
                "sensor_msgs/msg/CameraInfo",
                ns,
                li.encode(),
            );
            log.add(
                "/stereo/right/camera_info",
                "sensor_msgs/msg/CameraInfo",
                rns,
                ri.encode(),
            );
            // A left image 0.4 s before the flight without a right partner: reported, unused.
            let early = ns - 400_000_000;
            log.add(
                "/stereo/left/image_raw",
                "sensor_msgs/msg/Image",
                early,
                mono8(early, &l, 0),
            );
        }
    }
    log.write(path);
    poses.len()
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Messages of an MCAP file by topic: (schema name, schema encoding, message encoding,
/// messages).
#[allow(clippy::type_complexity)]
fn read_back(p: &Path) -> BTreeMap<String, (String, String, String, Vec<Vec<u8>>)> {
    let bytes = std::fs::read(p).unwrap();
    let mut out: BTreeMap<String, (String, String, String, Vec<Vec<u8>>)> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let s = m.channel.schema.as_ref().unwrap();
        let e = out.entry(m.channel.topic.clone()).or_insert_with(|| {
            // The schema record holds a JSON Schema whose title is the schema name.
            let js: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
            assert_eq!(js["title"], s.name.as_str());
            (
                s.name.clone(),
                s.encoding.clone(),
                m.channel.message_encoding.clone(),
                Vec::new(),
            )
        });
        e.3.push(m.data.into_owned());
    }
    out
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| -> u32 {
        match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a') as u32 + 26,
            b'0'..=b'9' => (c - b'0') as u32 + 52,
            b'+' => 62,
            b'/' => 63,
            _ => panic!("not base64: {c}"),
        }
    };
    let b = s.as_bytes();
    let mut out = Vec::new();
    for q in b.chunks(4) {
        let pad = q.iter().filter(|&&c| c == b'=').count();
        let n = q
            .iter()
            .map(|&c| if c == b'=' { 0 } else { val(c) })
            .fold(0u32, |a, v| a << 6 | v);
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..3 - pad]);
    }
    out
}

#[test]
fn stereo_flight_via_mcap_gives_the_same_obstacles_csv_as_the_folder() {
    let d = tmp("flight");
    let log = d.join("flight.mcap");
    let n = write_flight_log(&log);
    let folder = assets().join("vista/flight_sign");
    let truth = folder.join("truth.json");
    let (out_f, out_m) = (d.join("folder"), d.join("mcap"));
    let fox = d.join("results.mcap");
    let o = vigil(&[
        "vista",
        "run",
        folder.to_str().unwrap(),
        "--out",
        out_f.to_str().unwrap(),
        "--panel-every",
        "0",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = d.join("summary.json");
    let o = vigil(&[
        "vista",
        "run",
        "--mcap",
        log.to_str().unwrap(),
        "--left-topic",
        "/stereo/left/image_raw",
        "--right-topic",
        "/stereo/right/image_raw",
        "--odom-topic",
        "/odom",
        "--truth",
        truth.to_str().unwrap(),
        "--out",
        out_m.to_str().unwrap(),
        "--panel-every",
        "0",
        "--json",
        summary.to_str().unwrap(),
        "--mcap-out",
        fox.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let a = std::fs::read(out_f.join("obstacles.csv")).unwrap();
    let b = std::fs::read(out_m.join("obstacles.csv")).unwrap();
    let rows = a.iter().filter(|&&c| c == b'\n').count() - 1;
    assert!(rows >= 3, "the flight detects its obstacle: {rows} rows");
    assert_eq!(
        String::from_utf8_lossy(&a),
        String::from_utf8_lossy(&b),
        "obstacles.csv differs"
    );
    assert_eq!(
        std::fs::read(out_f.join("eval.csv")).unwrap(),
        std::fs::read(out_m.join("eval.csv")).unwrap(),
        "eval.csv differs"
    );
    // The summary reports the pairing: the early left image was not used.
    let s = read_json(&summary);
    assert_eq!(s["frames"], n);
    assert_eq!(s["left_messages"], n + 1);
    assert_eq!(s["unmatched_left"], 1);
    assert_eq!(s["unmatched_right"], 0);
    assert_eq!(s["no_pose"], 0);
    assert_eq!(s["max_pair_dt_ms"], 1.5);
    assert_eq!(
        s["calib_from"],
        "/stereo/left/camera_info, /stereo/right/camera_info"
    );
    assert!(
        err.contains("1 left image(s) without a right image"),
        "{err}"
    );

    // The Foxglove output: schemas, counts, JSON.
    let t = read_back(&fox);
    let topics: Vec<&str> = t.keys().map(|k| k.as_str()).collect();
    assert_eq!(
        topics,
        [
            "/vigil/vista/camera",
            "/vigil/vista/disparity",
            "/vigil/vista/obstacles",
            "/vigil/vista/trajectory"
        ]
    );
    for (topic, schema, count) in [
        ("/vigil/vista/camera", "foxglove.PoseInFrame", n),
        ("/vigil/vista/disparity", "foxglove.RawImage", n),
        ("/vigil/vista/obstacles", "foxglove.SceneUpdate", n),
        ("/vigil/vista/trajectory", "foxglove.PosesInFrame", 1),
    ] {
        let (s, se, me, msgs) = &t[topic];
        assert_eq!(
            (s.as_str(), se.as_str(), me.as_str()),
            (schema, "jsonschema", "json")
        );
        assert_eq!(msgs.len(), count, "{topic}");
    }
    let csv = String::from_utf8_lossy(&a).to_string();
    for (k, m) in t["/vigil/vista/obstacles"].3.iter().enumerate() {
        let j: serde_json::Value = serde_json::from_slice(m).unwrap();
        let want = csv
            .lines()
            .skip(1)
            .filter(|l| l.split(',').next() == Some(&k.to_string()))
            .count();
        let ents = j["entities"].as_array().unwrap();
        assert_eq!(ents.len(), want, "frame {k} obstacles");
        for e in ents {
            assert_eq!(e["frame_id"], "odom");
            let sz = &e["spheres"][0]["size"];
            assert!(sz["x"].as_f64().unwrap() > 0.0 && sz["z"].as_f64().unwrap() > 0.0);
        }
    }
    let j: serde_json::Value = serde_json::from_slice(&t["/vigil/vista/disparity"].3[0]).unwrap();
    assert_eq!(
        (j["width"].as_u64(), j["height"].as_u64()),
        (Some(320), Some(240))
    );
    assert_eq!(j["encoding"], "32FC1");
    assert_eq!(j["timestamp"]["sec"], BASE_NS / 1_000_000_000);
    let px = base64_decode(j["data"].as_str().unwrap());
    assert_eq!(px.len(), 320 * 240 * 4);
    let disp: Vec<f32> = px
        .chunks(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .filter(|v| v.is_finite())
        .collect();
    // Valid disparities lie in [0, D) of the run; invalid ones are +inf.
    let d_max = s["disparities"].as_f64().unwrap() as f32;
    assert!(
        disp.len() > 320 * 240 / 10,
        "{} valid disparities",
        disp.len()
    );
    assert!(
        disp.iter().all(|&v| (0.0..d_max).contains(&v)),
        "D = {d_max}"
    );
    let j: serde_json::Value = serde_json::from_slice(&t["/vigil/vista/trajectory"].3[0]).unwrap();
    assert_eq!(j["poses"].as_array().unwrap().len(), n);
    let _ = std::fs::remove_dir_all(&d);
}

/// A small textured gray image.
fn texture(w: usize, h: usize, seed: u64) -> Gray8 {
    let mut g = Gray8::new(w, h).unwrap();
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    for v in g.data.iter_mut() {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        *v = (s >> 56) as u8;
    }
    g
}

fn encode(img: image::DynamicImage, f: image::ImageFormat) -> Vec<u8> {
    let mut c = std::io::Cursor::new(Vec::new());
    img.write_to(&mut c, f).unwrap();
    c.into_inner()
}

/// Colour image messages: Image rgb8 / bgr8 with padding; the gray image must equal what a
/// colour PNG of the same pixels gives in a folder (`Gray8::load`).
#[test]
fn every_image_encoding_decodes_as_the_folder_form_would() {
    let d = tmp("enc");
    let (w, h) = (48usize, 32usize);
    let mut rgb = image::RgbImage::new(w as u32, h as u32);
    let (a, b, c) = (texture(w, h, 1), texture(w, h, 2), texture(w, h, 3));
    for (i, p) in rgb.pixels_mut().enumerate() {
        *p = image::Rgb([a.data[i], b.data[i], c.data[i]]);
    }
    let png_rgb = encode(
        image::DynamicImage::ImageRgb8(rgb.clone()),
        image::ImageFormat::Png,
    );
    std::fs::write(d.join("c.png"), &png_rgb).unwrap();
    let want_colour = Gray8::load(d.join("c.png")).unwrap();
    let gray = texture(w, h, 4);
    let jpg = encode(
        image::DynamicImage::ImageLuma8(
            image::GrayImage::from_raw(w as u32, h as u32, gray.data.clone()).unwrap(),
        ),
        image::ImageFormat::Jpeg,
    );
    std::fs::write(d.join("g.jpg"), &jpg).unwrap();
    let want_jpg = Gray8::load(d.join("g.jpg")).unwrap();
    let png_gray = encode(
        image::DynamicImage::ImageLuma8(
            image::GrayImage::from_raw(w as u32, h as u32, gray.data.clone()).unwrap(),
        ),
        image::ImageFormat::Png,
    );
    let colour_msg = |ns: i64, enc: &str, pad: usize| {
        let step = w * 3 + pad;
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let p = rgb.get_pixel(x as u32, y as u32).0;
                if enc == "bgr8" {
                    data.extend_from_slice(&[p[2], p[1], p[0]]);
                } else {
                    data.extend_from_slice(&p);
                }
            }
            data.extend(std::iter::repeat_n(7, pad));
        }
        Image {
            header: hdr(ns, "cam"),
            height: h as u32,
            width: w as u32,
            encoding: enc.into(),
            is_bigendian: 0,
            step: step as u32,
            data: &data,
        }
        .encode()
    };
    let info_l = CameraInfo::pinhole(w as u32, h as u32, 40.0, 23.5, 15.5, 0.0);
    let info_r = CameraInfo::pinhole(w as u32, h as u32, 40.0, 23.5, 15.5, -40.0 * 0.1);
    // Pairs: (left encoding, right encoding) per frame, 100 ms apart.
    let cases = [
        ("rgb8", "bgr8"),
        ("mono8", "png"),
        ("bgr8", "jpeg"),
        ("rgb8", "mono8"),
    ];
    let mut log = Log {
        compression: Some(mcap::Compression::Zstd),
        ..Default::default()
    };
    log.add(
        "/l/camera_info",
        "sensor_msgs/msg/CameraInfo",
        BASE_NS,
        info_l.encode(),
    );
    log.add(
        "/r/camera_info",
        "sensor_msgs/msg/CameraInfo",
        BASE_NS,
        info_r.encode(),
    );
    let expect = |enc: &str| match enc {
        "rgb8" | "bgr8" => want_colour.clone(),
        "jpeg" => want_jpg.clone(),
        _ => gray.clone(),
    };
    let mut want = Vec::new();
    for (k, (le, re)) in cases.iter().enumerate() {
        let ns = BASE_NS + k as i64 * 100_000_000;
        for (topic, enc, pad) in [("/l/image", le, 5), ("/r/image", re, 0)] {
            let (schema, data) = match *enc {
                "rgb8" | "bgr8" => ("sensor_msgs/msg/Image", colour_msg(ns, enc, pad)),
                "mono8" => ("sensor_msgs/msg/Image", mono8(ns, &gray, pad)),
                "png" => (
                    "sensor_msgs/msg/CompressedImage",
                    compressed(ns, "png", &png_gray),
                ),
                _ => (
                    "sensor_msgs/msg/CompressedImage",
                    compressed(ns, "jpeg", &jpg),
                ),
            };
            // Image and CompressedImage cannot share a topic: one topic per schema.
            let topic = format!("{topic}_{}", schema.rsplit('/').next().unwrap());
            log.add(&topic, schema, ns, data);
        }
        want.push((expect(le), expect(re)));
        // Odometry between frames: the pose is interpolated at the image stamps.
        let yaw = (k as f64 * 10.0).to_radians();
        log.add(
            "/odom",
            "nav_msgs/msg/Odometry",
            ns - 50_000_000,
            Odometry::at(
                ns - 50_000_000,
                "map",
                [k as f64, 0.0, 1.0],
                [0.0, 0.0, (0.5 * yaw).sin(), (0.5 * yaw).cos()],
            )
            .encode(),
        );
    }
    let end = BASE_NS + 350_000_000;
    log.add(
        "/odom",
        "nav_msgs/msg/Odometry",
        end,
        level_odometry(end, [4.0, 0.0, 1.0], 50.0),
    );
    let p = d.join("enc.mcap");
    log.write(&p);
    // Each side combines two topics (Image and CompressedImage); open one pair of topics
    // at a time and check the frames it holds.
    for (lt, rt) in [
        ("/l/image_Image", "/r/image_Image"),
        ("/l/image_Image", "/r/image_CompressedImage"),
    ] {
        let mut src = vigil::mcap::vista::VistaSource::new(&p, lt, rt);
        src.odom_topic = Some("/odom".into());
        src.left_info_topic = Some("/l/camera_info".into());
        src.right_info_topic = Some("/r/camera_info".into());
        let lg = vigil::mcap::vista::open(&src).unwrap();
        let mem = lg.sequence.memory.clone().unwrap();
        let frames: Vec<usize> = (0..cases.len())
            .filter(|&k| {
                let r_img = cases[k].1 == "mono8" || cases[k].1.ends_with('8');
                r_img == rt.ends_with("_Image")
            })
            .collect();
        assert_eq!(mem.len(), frames.len(), "{lt} {rt}");
        for (i, &k) in frames.iter().enumerate() {
            let (l, r) = mem[i].as_ref().unwrap();
            assert_eq!(l, &want[k].0, "frame {k} left ({})", cases[k].0);
            assert_eq!(r, &want[k].1, "frame {k} right ({})", cases[k].1);
            // Interpolated half way between odometry at k·10° and the next message.
            let pose = lg.sequence.poses[i].1;
            let next_yaw = if k + 1 < cases.len() {
                (k + 1) as f64 * 10.0
            } else {
                40.0
            };
            let yaw = 0.5 * (k as f64 * 10.0 + next_yaw);
            assert!((pose.heading_deg - (90.0 - yaw)).abs() < 1e-9, "{pose:?}");
            assert!((pose.position[0] - (k as f64 + 0.5)).abs() < 1e-12);
            assert!(pose.pitch_deg.abs() < 1e-9 && pose.roll_deg.abs() < 1e-9);
        }
        assert_eq!(lg.report.interpolated_poses, frames.len());
        assert_eq!(lg.world_frame, "map");
        // The camera infos give the rectified pinhole pair: f 40, baseline 0.1.
        assert_eq!(lg.sequence.calib.f, 40.0);
        assert!((lg.sequence.calib.baseline - 0.1).abs() < 1e-15);
        assert!(lg.sequence.rectification.is_none());
        assert_eq!(lg.sequence.pair(0).unwrap(), mem[0].clone().unwrap());
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Raw cameras (distortion, rectification rotations): vigil rectifies, with the baseline of
/// the camera infos.
#[test]
fn raw_camera_infos_give_a_rectified_calibration() {
    let d = tmp("raw");
    let (w, h) = (64u32, 48u32);
    let a = 1.5f64.to_radians();
    let (s, c) = a.sin_cos();
    let mut li = CameraInfo::pinhole(w, h, 50.0, 31.5, 23.5, 0.0);
    li.d = vec![-0.05, 0.01, 0.0, 0.0, 0.0];
    li.k = [52.0, 0.0, 32.0, 0.0, 51.0, 24.0, 0.0, 0.0, 1.0];
    li.r = [c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c];
    let mut ri = CameraInfo::pinhole(w, h, 50.0, 31.5, 23.5, -50.0 * 0.12);
    ri.d = vec![-0.04, 0.0, 0.0, 0.0, 0.0];
    ri.k = [53.0, 0.0, 31.0, 0.0, 52.0, 23.0, 0.0, 0.0, 1.0];
    let mut log = Log::default();
    log.add(
        "/a/camera_info",
        "sensor_msgs/msg/CameraInfo",
        BASE_NS,
        li.encode(),
    );
    log.add(
        "/b/camera_info",
        "sensor_msgs/msg/CameraInfo",
        BASE_NS,
        ri.encode(),
    );
    let g = texture(w as usize, h as usize, 9);
    log.add(
        "/a/image",
        "sensor_msgs/msg/Image",
        BASE_NS,
        mono8(BASE_NS, &g, 0),
    );
    log.add(
        "/b/image",
        "sensor_msgs/msg/Image",
        BASE_NS,
        mono8(BASE_NS, &g, 0),
    );
    log.add(
        "/odom",
        "nav_msgs/msg/Odometry",
        BASE_NS,
        level_odometry(BASE_NS, [0.0; 3], 0.0),
    );
    let p = d.join("raw.mcap");
    log.write(&p);
    let mut src = vigil::mcap::vista::VistaSource::new(&p, "/a/image", "/b/image");
    src.odom_topic = Some("/odom".into());
    // The camera_info topics beside the image topics are found without flags.
    let lg = vigil::mcap::vista::open(&src).unwrap();
    let cal = &lg.sequence.calibration;
    assert_eq!(cal.left.fx, 52.0);
    assert_eq!(cal.left.dist[0], -0.05);
    assert!((cal.R[0][2] - s).abs() < 1e-12);
    let r = lg
        .sequence
        .rectification
        .as_ref()
        .expect("raw cameras are rectified");
    assert!((r.baseline - 0.12).abs() < 1e-9, "{}", r.baseline);
    assert_eq!(lg.sequence.calib.baseline, r.baseline);
    // Forced rectified: the P cameras, no rectification.
    src.calib_source = vigil::mcap::ros::CalibSource::Rectified;
    let lg = vigil::mcap::vista::open(&src).unwrap();
    assert!(lg.sequence.rectification.is_none());
    assert_eq!(lg.sequence.calib.f, 50.0);
    let _ = std::fs::remove_dir_all(&d);
}

/// A small valid stereo log for the error cases.
fn small_log(extra: impl FnOnce(&mut Log)) -> Log {
    let g = texture(32, 24, 5);
    let mut log = Log::default();
    let li = CameraInfo::pinhole(32, 24, 30.0, 15.5, 11.5, 0.0);
    let ri = CameraInfo::pinhole(32, 24, 30.0, 15.5, 11.5, -3.0);
    log.add(
        "/cam/left/camera_info",
        "sensor_msgs/msg/CameraInfo",
        BASE_NS,
        li.encode(),
    );
    log.add(
        "/cam/right/camera_info",
        "sensor_msgs/msg/CameraInfo",
        BASE_NS,
        ri.encode(),
    );
    for k in 0..3 {
        let ns = BASE_NS + k * 200_000_000;
        log.add(
            "/cam/left/image",
            "sensor_msgs/msg/Image",
            ns,
            mono8(ns, &g, 0),
        );
        log.add(
            "/cam/right/image",
            "sensor_msgs/msg/Image",
            ns,
            mono8(ns, &g, 0),
        );
        log.add(
            "/odom",
            "nav_msgs/msg/Odometry",
            ns,
            level_odometry(ns, [0.0, k as f64, 2.0], 0.0),
        );
    }
    extra(&mut log);
    log
}

fn open_err(p: &Path, left: &str) -> String {
    let mut src = vigil::mcap::vista::VistaSource::new(p, left, "/cam/right/image");
    src.odom_topic = Some("/odom".into());
    src.left_info_topic = Some("/cam/left/camera_info".into());
    src.right_info_topic = Some("/cam/right/camera_info".into());
    match vigil::mcap::vista::open(&src) {
        Ok(_) => panic!("{} {left}: opened", p.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_logs_give_errors_naming_the_file_topic_and_field() {
    let d = tmp("errors");
    let p = d.join("ok.mcap");
    small_log(|_| {}).write(&p);
    let name = p.display().to_string();
    // A missing topic: the error lists the topics there are.
    let e = open_err(&p, "/cam/left/nope");
    assert!(
        e.contains(&name) && e.contains("/cam/left/nope") && e.contains("not in the file"),
        "{e}"
    );
    assert!(
        e.contains("/cam/left/image (sensor_msgs/msg/Image, 3 messages)"),
        "{e}"
    );
    // A topic of the wrong type.
    let e = open_err(&p, "/odom");
    assert!(
        e.contains("topic /odom") && e.contains("nav_msgs/msg/Odometry"),
        "{e}"
    );
    // Truncated: the file cut at 60 %.
    let bytes = std::fs::read(&p).unwrap();
    let t = d.join("truncated.mcap");
    std::fs::write(&t, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let e = open_err(&t, "/cam/left/image");
    assert!(
        e.contains("truncated.mcap") && e.contains("truncated or damaged"),
        "{e}"
    );
    // Not MCAP at all.
    let n = d.join("not.mcap");
    std::fs::write(&n, b"hello").unwrap();
    assert!(open_err(&n, "/x").contains("not an MCAP file"));
    // A message encoding that is not CDR.
    let j = d.join("json.mcap");
    small_log(|l| {
        l.add_enc(
            "/cam/json/image",
            "sensor_msgs/msg/Image",
            "json",
            BASE_NS,
            b"{}".to_vec(),
        )
    })
    .write(&j);
    let e = open_err(&j, "/cam/json/image");
    assert!(
        e.contains("topic /cam/json/image") && e.contains("'json'") && e.contains("cdr"),
        "{e}"
    );
    // An image encoding vigil does not read: the message and the field are named.
    let m = d.join("mono16.mcap");
    small_log(|l| {
        let data = vec![0u8; 32 * 24 * 2];
        let im = Image {
            header: hdr(BASE_NS, "cam"),
            height: 24,
            width: 32,
            encoding: "mono16".into(),
            is_bigendian: 0,
            step: 64,
            data: &data,
        };
        l.add(
            "/cam/deep/image",
            "sensor_msgs/msg/Image",
            BASE_NS + 1,
            im.encode(),
        );
    })
    .write(&m);
    let e = open_err(&m, "/cam/deep/image");
    assert!(
        e.contains("topic /cam/deep/image, message 0")
            && e.contains("field encoding")
            && e.contains("mono16"),
        "{e}"
    );
    // A truncated CDR payload: topic, message index, log time and field.
    let c = d.join("cdr.mcap");
    small_log(|l| {
        let g = texture(32, 24, 1);
        let full = mono8(BASE_NS, &g, 0);
        l.add(
            "/cam/cut/image",
            "sensor_msgs/msg/Image",
            BASE_NS + 7,
            full[..full.len() - 10].to_vec(),
        );
    })
    .write(&c);
    let e = open_err(&c, "/cam/cut/image");
    assert!(
        e.contains("message 0 (log time 1700000000000000007 ns)") && e.contains("field data"),
        "{e}"
    );
    // Corrupt pixels only fail their frame: the run skips it and says why.
    let z = d.join("pixels.mcap");
    small_log(|l| {
        let bad = compressed(BASE_NS, "png", b"\x89PNG\r\n\x1a\nnot really");
        l.add(
            "/cam/png/image",
            "sensor_msgs/msg/CompressedImage",
            BASE_NS,
            bad,
        );
    })
    .write(&z);
    let mut src = vigil::mcap::vista::VistaSource::new(&z, "/cam/png/image", "/cam/right/image");
    src.odom_topic = Some("/odom".into());
    src.left_info_topic = Some("/cam/left/camera_info".into());
    src.right_info_topic = Some("/cam/right/camera_info".into());
    let lg = vigil::mcap::vista::open(&src).unwrap();
    assert_eq!(lg.report.undecodable_images, 1);
    let e = lg.sequence.pair(0).unwrap_err().to_string();
    assert!(
        e.contains("topic /cam/png/image, message 0") && e.contains("field data"),
        "{e}"
    );
    // No calibration and no poses: the errors say which flags give them.
    let mut src = vigil::mcap::vista::VistaSource::new(&p, "/cam/left/image", "/cam/right/image");
    let e = vigil::mcap::vista::open(&src).unwrap_err().to_string();
    assert!(e.contains("--odom-topic") && e.contains("/odom"), "{e}");
    src.odom_topic = Some("/odom".into());
    src.left_info_topic = Some("/cam/right/camera_info".into());
    src.right_info_topic = Some("/cam/left/camera_info".into());
    let e = vigil::mcap::vista::open(&src).unwrap_err().to_string();
    assert!(e.contains("p[3]") && e.contains("baseline"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn compressed_chunks_read_and_an_unknown_compression_is_named() {
    let d = tmp("chunks");
    for (name, comp) in [
        ("zstd", mcap::Compression::Zstd),
        ("lz4", mcap::Compression::Lz4),
    ] {
        let p = d.join(format!("{name}.mcap"));
        let mut log = small_log(|_| {});
        log.compression = Some(comp);
        log.write(&p);
        let mut src =
            vigil::mcap::vista::VistaSource::new(&p, "/cam/left/image", "/cam/right/image");
        src.odom_topic = Some("/odom".into());
        let lg = vigil::mcap::vista::open(&src).unwrap();
        assert_eq!(lg.sequence.len(), 3, "{name}");
        if name == "lz4" {
            // Rename the chunk compression (length-prefixed "lz4") to one nobody reads.
            let mut b = std::fs::read(&p).unwrap();
            let pat = [3u8, 0, 0, 0, b'l', b'z', b'4'];
            let mut hits = 0;
            for i in 0..b.len() - pat.len() {
                if b[i..i + pat.len()] == pat {
                    b[i + 6] = b'X';
                    hits += 1;
                }
            }
            assert!(hits >= 1);
            let q = d.join("unknown.mcap");
            std::fs::write(&q, &b).unwrap();
            let e = open_err(&q, "/cam/left/image");
            assert!(e.contains("unknown.mcap") && e.contains("'lzX'"), "{e}");
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn cli_mcap_info_and_errors() {
    let d = tmp("cli");
    let p = d.join("log.mcap");
    small_log(|l| {
        l.add_enc(
            "/chatter",
            "std_msgs/msg/String",
            "cdr",
            BASE_NS,
            vec![0, 1, 0, 0, 1, 0, 0, 0, 0],
        );
    })
    .write(&p);
    let o = vigil(&["mcap", "info", p.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let line = |t: &str| {
        out.lines()
            .find(|l| l.starts_with(t))
            .unwrap_or("")
            .to_string()
    };
    assert!(
        line("/cam/left/image ").contains("sensor_msgs/msg/Image")
            && line("/cam/left/image ").contains("image"),
        "{out}"
    );
    assert!(
        line("/cam/left/camera_info").contains("calibration"),
        "{out}"
    );
    assert!(
        line("/odom").contains("poses") && line("/odom").contains(" 3 "),
        "{out}"
    );
    assert!(line("/chatter").trim_end().ends_with('-'), "{out}");
    assert!(
        out.contains("topics=6") && out.contains("usable_topics=5"),
        "{out}"
    );
    // A missing topic through the CLI: non-zero exit, the message on stderr.
    let o = vigil(&[
        "vista",
        "run",
        "--mcap",
        p.to_str().unwrap(),
        "--left-topic",
        "/cam/left/missing",
        "--right-topic",
        "/cam/right/image",
        "--odom-topic",
        "/odom",
        "--out",
        d.join("out").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("/cam/left/missing") && e.contains("not in the file"),
        "{e}"
    );
    // --left-topic without --mcap is refused by the parser.
    let o = vigil(&["vista", "run", "x", "--out", "y", "--left-topic", "/a"]);
    assert!(!o.status.success());
    let _ = std::fs::remove_dir_all(&d);
}

/// The bundled sonar tank sequence through `cml run --mcap` writes the same map,
/// trajectory, associations and innovations as the folder form.
#[test]
fn sonar_tank_via_mcap_gives_the_same_cml_outputs_as_the_folder() {
    let d = tmp("sonar");
    let dir = assets().join("sonar/sim_tank");
    let mut log = Log::default();
    let mut n = 0;
    let mut sidecars: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()) == Some("toml")
                && p.file_name().unwrap() != "sequence.toml"
        })
        .collect();
    sidecars.sort();
    for sc in &sidecars {
        let t: toml::Table = toml::from_str(&std::fs::read_to_string(sc).unwrap()).unwrap();
        let time = t["time"].as_float().unwrap();
        let img = Gray8::load(dir.join(t["image"].as_str().unwrap())).unwrap();
        let ns = BASE_NS + (time * 1e9).round() as i64;
        log.add(
            "/sonar/image",
            "sensor_msgs/msg/Image",
            ns,
            mono8(ns, &img, 2),
        );
        n += 1;
    }
    let p = d.join("tank.mcap");
    log.write(&p);
    let (out_f, out_m) = (d.join("folder"), d.join("mcap"));
    let o = vigil(&[
        "cml",
        "run",
        dir.to_str().unwrap(),
        "--out",
        out_f.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fox = d.join("cml.mcap");
    let o = vigil(&[
        "cml",
        "run",
        "--mcap",
        p.to_str().unwrap(),
        "--sonar-topic",
        "/sonar/image",
        "--sonar-sidecar",
        sidecars[0].to_str().unwrap(),
        "--settings",
        dir.join("sequence.toml").to_str().unwrap(),
        "--truth",
        dir.join("truth.json").to_str().unwrap(),
        "--out",
        out_m.to_str().unwrap(),
        "--mcap-out",
        fox.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "map.json",
        "trajectory.csv",
        "associations.csv",
        "innovations.csv",
    ] {
        assert_eq!(
            String::from_utf8_lossy(&std::fs::read(out_f.join(f)).unwrap()),
            String::from_utf8_lossy(&std::fs::read(out_m.join(f)).unwrap()),
            "{f} differs"
        );
    }
    let map = read_json(&out_m.join("map.json"));
    let targets = map["targets"].as_array().unwrap().len();
    assert!(targets >= 1);
    let t = read_back(&fox);
    assert_eq!(t["/vigil/cml/pose"].3.len(), n);
    assert_eq!(t["/vigil/cml/pose"].0, "foxglove.PoseInFrame");
    assert_eq!(t["/vigil/cml/trajectory"].3.len(), 1);
    let j: serde_json::Value = serde_json::from_slice(&t["/vigil/cml/map"].3[0]).unwrap();
    assert_eq!(t["/vigil/cml/map"].0, "foxglove.SceneUpdate");
    assert_eq!(j["entities"].as_array().unwrap().len(), targets);
    let j: serde_json::Value = serde_json::from_slice(&t["/vigil/cml/trajectory"].3[0]).unwrap();
    assert_eq!(j["poses"].as_array().unwrap().len(), n);
    // Without a sidecar the run is refused, saying how to give one.
    let o = vigil(&[
        "cml",
        "run",
        "--mcap",
        p.to_str().unwrap(),
        "--sonar-topic",
        "/sonar/image",
        "--out",
        d.join("x").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--sonar-sidecar") && e.contains("[sidecar]"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
