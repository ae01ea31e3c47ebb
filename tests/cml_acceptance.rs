//! CML acceptance suites (issue 10) on sequences from an independent image simulator
//! (tests/common/sonar_indep.rs: TVG gain against spreading loss, Rician targets on
//! Rayleigh speckle, shadows, world-fixed seabed texture, alternating mechanical sweeps,
//! near-face cylinder echoes), run through the whole chain from the PNG frames.
//!
//! `VIGIL_FULL_SUITE=1` runs all 20 seeds per suite and asserts the targets (the
//! acceptance test proper). `cargo test` runs a fixed subset of seeds (0–2) and asserts
//! regression guards at the levels measured on that subset. No vigil parameter was tuned
//! on these suites; the simulator's image model was adjusted once after looking at the
//! frames of mechanical seed 0 and multibeam seed 0 (echoes too weak to survive a median
//! filter). Seeds 3–19 were held out until the final full run (mechanical 12 and multibeam
//! 11 were run once during development, nothing was changed after). Numbers are printed
//! (`-- --nocapture`).
//!
//! A later round (the health drift/heading checks, `CmlParams::for_images`: σ_φ1, deletion
//! after 10 misses, new-track exclusion and duplicate merge) was chosen looking at all 20
//! seeds of both suites, so seeds 0–19 are no longer held out. Seeds 20–29 were never run
//! before that round was fixed and are the held-out check now:
//! `VIGIL_SUITE_SEEDS=20-29 VIGIL_FULL_SUITE=1 cargo test --test cml_acceptance`.
//!
//! A third round (cml-img) changed two things, looking at seeds 0–19 only: the strict
//! association here follows the README's definition (a confirmed track's first and
//! tentative returns count as returns of the map target it became; the committed-label-only
//! figure is printed beside it), and the sequences state `lateral_velocity_sigma` (the
//! vehicle does not slip sideways; 0.2 × its speed, chosen between 0.05, 0.2 and 0.5 on
//! seeds 0–19). Seeds 20–29 were run once after that, nothing changed after.
//!
//! A fourth round (nees), looking at seeds 0–19 only, set the health monitor's heading and
//! drift limits (6°, 6.5 % of the path) and the image default `delete_misses = 15`; seeds
//! 20–29 were run once after, nothing changed after. `VIGIL_SUITE_DUMP=DIR` writes each
//! run's frames and map updates as CSV, `VIGIL_SUITE_CONFIG` applies a CML config (TOML
//! tables) on top of the defaults (studies only; the suites assert the defaults).

mod common;

use common::sonar_indep::{self, IndepConfig};
use std::collections::HashMap;
use std::path::PathBuf;
use vigil::frontend::{Detection, Readback};
use vigil::pipeline::cml::{run_sequence, CmlParams, CmlResult};
use vigil::sonar::sim::SequenceSettings;
use vigil::sonar::SonarSequence;
use vigil::track::Association;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vigil-tests-accept-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn full() -> bool {
    std::env::var("VIGIL_FULL_SUITE").is_ok_and(|v| v == "1")
}

/// Seeds of a suite: all 20 with VIGIL_FULL_SUITE=1, else `subset`; `VIGIL_SUITE_SEEDS=a-b`
/// runs seeds a..=b instead (the held-out seeds 20–29, see the module docs).
fn seeds(subset: &[u64]) -> Vec<u64> {
    if let Some((a, b)) = std::env::var("VIGIL_SUITE_SEEDS")
        .ok()
        .and_then(|v| {
            v.split_once('-')
                .map(|(a, b)| (a.parse().ok(), b.parse().ok()))
        })
        .and_then(|(a, b)| Some((a?, b?)))
    {
        return (a..=b).collect();
    }
    if full() {
        (0..20).collect()
    } else {
        subset.to_vec()
    }
}

/// Scores of one run, computed here from the run's records and the simulator's truth
/// (not from vigil's self-reported score).
#[derive(Clone, Debug)]
struct Outcome {
    seed: u64,
    travelled: f64,
    final_error: f64,
    heading_error: f64,
    /// Strict association (the README's definition): a true return is correct iff its
    /// committed label — a track's first and tentative returns resolved to the map target
    /// that track became — is the one map target that stands for its true target (most
    /// returns of it; one map target stands for at most one true target, so duplicates and
    /// merges count as wrong).
    association: f64,
    /// The same with only the committed labels: a confirmed track's first (and tentative)
    /// returns count as wrong.
    association_committed: f64,
    /// Of the true targets with ≥ 5 returns, the fraction with a final map target within
    /// 0.5 m (one-to-one, nearest first).
    mapped: f64,
    seen5: usize,
    /// Final map targets not matched to a true target within 0.5 m.
    spurious: usize,
    returns: usize,
    clutter_returns: usize,
    /// vigil's health verdict (`ok`, `degraded`, `diverged`).
    health: String,
    /// True returns beyond the first of the same target in the same frame (split echoes):
    /// at most one per target and frame can be correct under the strict definition.
    duplicates: usize,
}

impl Outcome {
    /// Diverged by this suite's definition (not vigil's): final position error above 10 %
    /// of the distance travelled, or heading off by more than 10°.
    fn diverged(&self) -> bool {
        self.final_error > 0.10 * self.travelled || self.heading_error > 10f64.to_radians()
    }
    fn flagged(&self) -> bool {
        self.health != "ok"
    }
}

fn strict_association(r: &CmlResult, resolve_births: bool) -> (f64, usize) {
    let by_frame: HashMap<u64, &Vec<Association>> =
        r.committed.iter().map(|c| (c.frame, &c.labels)).collect();
    // The README's definition: the first return ("new target") and the tentative returns
    // of a track that was later confirmed count as returns of the map target it became
    // (`confirmed_keys`, the tracker's record of which track became which target). With
    // `resolve_births` off, only the committed label counts (the stricter reading).
    let labels = |i: usize| -> Vec<Association> {
        let l = by_frame
            .get(&(i as u64))
            .map(|l| (*l).clone())
            .unwrap_or_else(|| r.frames[i].labels.clone());
        if !resolve_births {
            return l;
        }
        l.into_iter()
            .map(|a| match a {
                Association::NewTarget(k) | Association::Tentative(k) => r
                    .confirmed_keys
                    .get(&k)
                    .map_or(a, |&id| Association::Target(id)),
                other => other,
            })
            .collect()
    };
    let mut votes: HashMap<(usize, u64), usize> = HashMap::new();
    let mut total = 0;
    for (i, f) in r.frames.iter().enumerate() {
        for (l, t) in labels(i).iter().zip(&f.truth_labels) {
            if let Some(ti) = t {
                total += 1;
                if let Association::Target(id) = l {
                    *votes.entry((*ti, *id)).or_default() += 1;
                }
            }
        }
    }
    // One-to-one: the largest vote counts first.
    let mut v: Vec<((usize, u64), usize)> = votes.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let (mut rep, mut used) = (HashMap::new(), std::collections::HashSet::new());
    for ((ti, id), _) in v {
        if !rep.contains_key(&ti) && !used.contains(&id) {
            rep.insert(ti, id);
            used.insert(id);
        }
    }
    let mut correct = 0;
    // Where the true returns went: [correct, another map target, tentative/new, clutter].
    let mut went = [0usize; 4];
    for (i, f) in r.frames.iter().enumerate() {
        for (l, t) in labels(i).iter().zip(&f.truth_labels) {
            let Some(ti) = t else { continue };
            match l {
                Association::Target(id) if rep.get(ti) == Some(id) => {
                    correct += 1;
                    went[0] += 1;
                }
                Association::Target(_) => went[1] += 1,
                Association::Tentative(_) | Association::NewTarget(_) => went[2] += 1,
                Association::FalseAlarm => went[3] += 1,
            }
        }
    }
    if resolve_births && std::env::var("VIGIL_SUITE_DETAIL").is_ok() {
        println!(
            "  true returns: correct {}, other map target {}, tentative/new {}, clutter {}",
            went[0], went[1], went[2], went[3]
        );
    }
    (
        if total > 0 {
            correct as f64 / total as f64
        } else {
            1.0
        },
        total,
    )
}

/// `VIGIL_SUITE_DUMP=DIR`: writes each run's per-frame records (`DIR/NAME_frames.csv`)
/// and map updates (`DIR/NAME_innov.csv`) for offline study of the health signals.
fn dump(name: &str, r: &CmlResult) {
    let Ok(dir) = std::env::var("VIGIL_SUITE_DUMP") else {
        return;
    };
    let dir = PathBuf::from(dir);
    let _ = std::fs::create_dir_all(&dir);
    let mut s = String::from("frame,t,x,y,psi,vx,vy,w,pxx,pyy,ppp,pxy,pxp,pyp,tx,ty,tpsi,obs,true_obs,in_view,targets,rejected\n");
    for f in &r.frames {
        let tp = f.truth_pose.unwrap_or([f64::NAN; 3]);
        let c = &f.P_vv;
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            f.index,
            f.t,
            f.state[0],
            f.state[1],
            f.state[2],
            f.state[3],
            f.state[4],
            f.state[5],
            c[(0, 0)],
            c[(1, 1)],
            c[(2, 2)],
            c[(0, 1)],
            c[(0, 2)],
            c[(1, 2)],
            tp[0],
            tp[1],
            tp[2],
            f.obs.len(),
            f.truth_labels.iter().flatten().count(),
            f.in_view,
            f.targets,
            f.rejected
        ));
    }
    let _ = std::fs::write(dir.join(format!("{name}_frames.csv")), s);
    let mut s = String::from("frame,target,nu_x,nu_y,s_x,s_y,nis,dof\n");
    for i in &r.innovations {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            i.frame, i.target, i.nu[0], i.nu[1], i.sigma[0], i.sigma[1], i.nis, i.dof
        ));
    }
    let _ = std::fs::write(dir.join(format!("{name}_innov.csv")), s);
    let _ = std::fs::write(
        dir.join(format!("{name}_health.txt")),
        format!("{:#?}\n", r.health),
    );
}

fn score(seed: u64, r: &CmlResult, travelled: f64) -> Outcome {
    let truth = r.truth.as_ref().expect("truth");
    let last = r.frames.last().expect("frames");
    let tp = last.truth_pose.expect("truth pose");
    let final_error = (last.state[0] - tp[0]).hypot(last.state[1] - tp[1]);
    let heading_error = vigil::sonar::frame::wrap_pi(last.state[2] - tp[2]).abs();
    let (association, returns) = strict_association(r, true);
    let (association_committed, _) = strict_association(r, false);
    let mut counts = vec![0usize; truth.targets.len()];
    let mut clutter_returns = 0;
    let mut duplicates = 0;
    for f in &r.frames {
        let mut per = vec![0usize; truth.targets.len()];
        for t in f.truth_labels.iter().flatten() {
            per[*t] += 1;
        }
        duplicates += per.iter().map(|&c| c.saturating_sub(1)).sum::<usize>();
        for t in &f.truth_labels {
            match t {
                Some(ti) => counts[*ti] += 1,
                None => clutter_returns += 1,
            }
        }
    }
    let est: Vec<[f64; 2]> = r.map.targets().map(|t| [t.x[0], t.x[1]]).collect();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (ti, t) in truth.targets.iter().enumerate() {
        for (k, e) in est.iter().enumerate() {
            let d = (e[0] - t.x).hypot(e[1] - t.y);
            if d <= 0.5 {
                pairs.push((d, ti, k));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut t_used, mut e_used) = (vec![false; truth.targets.len()], vec![false; est.len()]);
    for (_, ti, k) in pairs {
        if !t_used[ti] && !e_used[k] {
            t_used[ti] = true;
            e_used[k] = true;
        }
    }
    let seen5: Vec<usize> = (0..counts.len()).filter(|&i| counts[i] >= 5).collect();
    let mapped = if seen5.is_empty() {
        1.0
    } else {
        seen5.iter().filter(|&&i| t_used[i]).count() as f64 / seen5.len() as f64
    };
    Outcome {
        seed,
        travelled,
        final_error,
        heading_error,
        association,
        association_committed,
        mapped,
        seen5: seen5.len(),
        spurious: e_used.iter().filter(|u| !**u).count(),
        returns,
        clutter_returns,
        health: r.health.state.name().to_string(),
        duplicates,
    }
}

/// Runs one independent sequence through the whole chain (CPU front end: identical to
/// the GPU one, see tests/gpu_vs_cpu.rs) with the sequence's settings.
fn run_indep(cfg: &IndepConfig, name: &str, extra: &str) -> (CmlResult, f64) {
    let dir = tmp(name);
    let seq_sim = sonar_indep::write(cfg, &dir, extra);
    let seq = SonarSequence::open(&dir).unwrap();
    // what `vigil cml run DIR` starts from
    let mut p = CmlParams::for_images();
    p.apply_settings(&SequenceSettings::load(&dir).unwrap().unwrap())
        .unwrap();
    // `VIGIL_SUITE_CONFIG`: a CML config (TOML `[tracker]` / `[sensor]` / `[health]`)
    // applied on top, for studies of the defaults.
    if let Ok(text) = std::env::var("VIGIL_SUITE_CONFIG") {
        let c = vigil::pipeline::cml::CmlConfig::parse(&text, std::path::Path::new("env")).unwrap();
        p.apply_config(&c).unwrap();
    }
    let fp = p.frontend;
    let r = run_sequence(
        &seq,
        &p,
        |img| vigil::cpu::frontend::run(img, &fp, Readback::default()),
        |_| {},
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (r, seq_sim.travelled)
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let k = ((s.len() as f64 - 1.0) * q).round() as usize;
    s[k.min(s.len() - 1)]
}

/// The range-normalised detection these suites use (`detection` key of sequence.toml).
const DETECTION: &str = "detection = \"range\"";

#[test]
fn detection_key_of_sequence_toml_reaches_the_front_end() {
    let d = tmp("key");
    let mut c = IndepConfig::multibeam(3);
    c.frames = 2;
    sonar_indep::write(
        &c,
        &d,
        "detection = \"range:bands=8,noise=40,low=2.5,high=3.5,floor=20\"",
    );
    let s = SequenceSettings::load(&d).unwrap().unwrap();
    let mut p = CmlParams::default();
    p.apply_settings(&s).unwrap();
    match p.frontend.detection {
        Detection::Range(r) => {
            assert_eq!(r.bands, 8);
            assert_eq!(r.noise, 40.0);
            assert_eq!(r.low_factor, 2.5);
            assert_eq!(r.high_factor, 3.5);
            assert_eq!(r.floor, 20);
        }
        other => panic!("detection = {other:?}"),
    }
    // A bad value names the file and the key.
    std::fs::write(d.join("sequence.toml"), "detection = \"range:bands=0\"\n").unwrap();
    let e = SequenceSettings::load(&d).unwrap_err().to_string();
    assert!(
        e.contains("sequence.toml") && e.contains("detection") && e.contains("bands"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn mechanical_alternating_sweeps_final_error_within_5_percent_of_distance() {
    let mut out = Vec::new();
    for s in seeds(&[0, 1, 2]) {
        let cfg = IndepConfig::mechanical(s);
        let (r, travelled) = run_indep(&cfg, &format!("mech{s}"), DETECTION);
        dump(&format!("mech{s}"), &r);
        let o = score(s, &r, travelled);
        println!(
            "mechanical seed {s}: travelled {:.2} m, final error {:.3} m ({:.1} %), heading error {:.2}°, strict association {:.3} ({} returns, {} clutter), map {} targets (mapped {:.2} of {} seen ≥ 5×, spurious {}), health {}",
            o.travelled, o.final_error, 100.0 * o.final_error / o.travelled, o.heading_error.to_degrees(),
            o.association, o.returns, o.clutter_returns, r.map.n_targets(), o.mapped, o.seen5, o.spurious, o.health
        );
        if std::env::var("VIGIL_SUITE_DETAIL").is_ok() {
            println!("  {}", r.health.line());
        }
        out.push(o);
    }
    let rel: Vec<f64> = out.iter().map(|o| o.final_error / o.travelled).collect();
    let (med, worst) = (quantile(&rel, 0.5), quantile(&rel, 0.9));
    println!(
        "mechanical suite ({} seeds): final error / distance median {:.2} %, worst 10 % {:.2} %",
        rel.len(),
        100.0 * med,
        100.0 * worst
    );
    let unflagged: Vec<u64> = out
        .iter()
        .filter(|o| o.diverged() && !o.flagged())
        .map(|o| o.seed)
        .collect();
    let good: Vec<&Outcome> = out.iter().filter(|o| !o.diverged()).collect();
    let false_flags: Vec<u64> = good
        .iter()
        .filter(|o| o.flagged())
        .map(|o| o.seed)
        .collect();
    println!(
        "mechanical suite: {} diverged (error > 10 % of distance or heading > 10°), unflagged: {:?}; {} of {} good runs flagged (seeds {:?})",
        out.iter().filter(|o| o.diverged()).count(),
        unflagged,
        false_flags.len(),
        good.len(),
        false_flags
    );
    assert!(
        unflagged.is_empty(),
        "diverged without a health flag: seeds {unflagged:?}"
    );
    if full() {
        // The targets.
        assert!(
            med <= 0.05,
            "median final error {:.2} % of the distance",
            100.0 * med
        );
        assert!(
            worst <= 0.10,
            "worst 10 % final error {:.2} % of the distance",
            100.0 * worst
        );
    } else {
        // Regression guards on seeds 0–2 (measured 1.4 %, 7.8 %, 2.0 %; seed 1's 17° heading
        // error is flagged `degraded`).
        assert!(
            med <= 0.03,
            "median final error {:.2} % of the distance",
            100.0 * med
        );
        assert!(
            worst <= 0.09,
            "worst final error {:.2} % of the distance",
            100.0 * worst
        );
    }
}

#[test]
fn multibeam_pier_strict_association_mapping_and_spurious_targets() {
    let mut out = Vec::new();
    for s in seeds(&[0, 1, 2]) {
        let cfg = IndepConfig::multibeam(s);
        let (r, travelled) = run_indep(&cfg, &format!("mb{s}"), DETECTION);
        dump(&format!("mb{s}"), &r);
        let o = score(s, &r, travelled);
        println!(
            "multibeam seed {s}: strict association {:.3} (committed labels only {:.3}; {} returns, {} duplicates, {} clutter; vigil's own strict score {:.3}), mapped {:.2} of {} seen ≥ 5×, spurious {}, final error {:.3} m over {:.1} m, health {}",
            o.association, o.association_committed, o.returns, o.duplicates, o.clutter_returns,
            r.score.as_ref().map_or(f64::NAN, |s| s.accuracy),
            o.mapped, o.seen5, o.spurious, o.final_error, o.travelled, o.health
        );
        out.push(o);
    }
    let a: Vec<f64> = out.iter().map(|o| o.association).collect();
    let ac: Vec<f64> = out.iter().map(|o| o.association_committed).collect();
    let m: Vec<f64> = out.iter().map(|o| o.mapped).collect();
    let sp: Vec<f64> = out.iter().map(|o| o.spurious as f64).collect();
    println!(
        "multibeam suite ({} seeds): strict association (committed labels only) median {:.3} worst 10 % {:.3}",
        ac.len(),
        quantile(&ac, 0.5),
        quantile(&ac, 0.1)
    );
    println!(
        "multibeam suite ({} seeds): strict association median {:.3} worst 10 % {:.3}; mapped median {:.3} worst 10 % {:.3}; spurious median {} worst 10 % {}",
        a.len(),
        quantile(&a, 0.5),
        quantile(&a, 0.1),
        quantile(&m, 0.5),
        quantile(&m, 0.1),
        quantile(&sp, 0.5),
        quantile(&sp, 0.9)
    );
    let unflagged: Vec<u64> = out
        .iter()
        .filter(|o| o.diverged() && !o.flagged())
        .map(|o| o.seed)
        .collect();
    println!(
        "multibeam suite: {} diverged, unflagged: {:?}; {} of {} good runs flagged",
        out.iter().filter(|o| o.diverged()).count(),
        unflagged,
        out.iter().filter(|o| !o.diverged() && o.flagged()).count(),
        out.iter().filter(|o| !o.diverged()).count()
    );
    assert!(
        unflagged.is_empty(),
        "diverged without a health flag: seeds {unflagged:?}"
    );
    let (am, mm, sm) = (quantile(&a, 0.5), quantile(&m, 0.5), quantile(&sp, 0.5));
    if full() {
        // The targets.
        assert!(am >= 0.95, "median strict association {am:.3}");
        assert!(mm >= 0.90, "median mapped fraction {mm:.3}");
        assert!(sm <= 2.0, "median spurious {sm}");
    } else {
        // Regression guards on seeds 0–2 (measured: strict association 0.970, 0.988,
        // 0.945; mapped 1.00, 1.00, 1.00; spurious 8, 0, 3). The association and mapped
        // guards are the targets.
        assert!(am >= 0.95, "median strict association {am:.3}");
        assert!(mm >= 0.90, "median mapped fraction {mm:.3}");
        assert!(sm <= 4.0, "median spurious {sm}");
    }
}

/// Mean distance between the skew-compensated returns of true targets and the targets'
/// true head-frame positions at the frame reference time (frames 2..).
fn skew_residual(r: &CmlResult) -> f64 {
    let truth = r.truth.as_ref().unwrap();
    let (mut sum, mut n) = (0.0, 0usize);
    for f in r.frames.iter().skip(2) {
        let Some(p) = truth.pose_at(f.t) else {
            continue;
        };
        for (o, t) in f.obs.iter().zip(&f.truth_labels) {
            if let Some(ti) = t {
                let tt = truth.targets[*ti];
                let h = vigil::sonar::sim::to_head([p.x, p.y, p.psi], [tt.x, tt.y]);
                // The echo comes from the near face: the expected blob is a radius closer.
                let k = 1.0 - tt.radius / h[0].hypot(h[1]);
                sum += (o.x - k * h[0]).hypot(o.y - k * h[1]);
                n += 1;
            }
        }
    }
    assert!(
        n > 20,
        "only {n} returns; per frame (obs, labelled): {:?}",
        r.frames
            .iter()
            .map(|f| (f.obs.len(), f.truth_labels.iter().flatten().count()))
            .collect::<Vec<_>>()
    );
    sum / n as f64
}

#[test]
fn stated_sweep_direction_is_used_by_skew_compensation() {
    // A faster, turning vehicle so the sweep skew is large (≈ 0.2 m and 1.1° per sweep).
    let mut cfg = IndepConfig::mechanical(4);
    cfg.speed = 0.1;
    cfg.speed_mod = 0.0;
    cfg.yaw_rate = 0.01;
    cfg.period = 1e6;
    cfg.frames = 10;
    // Near the sector sides (±30–38°), where left→right and right→left acquisition times
    // differ most.
    cfg.cylinders = [(5.0, 2.0), (5.2, -2.1), (4.4, 2.4), (4.6, -2.5)]
        .iter()
        .map(|&(x, y)| sonar_indep::Cylinder {
            x,
            y,
            radius: 0.12,
            strength: 220.0,
        })
        .collect();
    cfg.p_d = 1.0;
    cfg.clutter_per_frame = 0.0;
    let dir = tmp("sweep");
    sonar_indep::write(&cfg, &dir, DETECTION);
    let run = || {
        let seq = SonarSequence::open(&dir).unwrap();
        let mut p = CmlParams::default();
        p.apply_settings(&SequenceSettings::load(&dir).unwrap().unwrap())
            .unwrap();
        let fp = p.frontend;
        run_sequence(
            &seq,
            &p,
            |img| vigil::cpu::frontend::run(img, &fp, Readback::default()),
            |_| {},
        )
        .unwrap()
    };
    let stated = skew_residual(&run());
    // The same frames with the `sweep` keys removed: every sweep is read as left→right.
    let mut rewritten = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") && !p.ends_with("sequence.toml") {
            let t = std::fs::read_to_string(&p).unwrap();
            if t.contains("sweep") {
                rewritten += 1;
            }
            let kept: String = t
                .lines()
                .filter(|l| !l.trim_start().starts_with("sweep"))
                .map(|l| format!("{l}\n"))
                .collect();
            std::fs::write(&p, kept).unwrap();
        }
    }
    assert_eq!(rewritten, 5, "every second frame sweeps right to left");
    let unstated = run_residual_or(&dir, run);
    println!(
        "skew residual: sweep stated {:.3} m, sweep ignored {:.3} m",
        stated, unstated
    );
    assert!(
        stated < 0.8 * unstated,
        "stated {stated:.3} m vs ignored {unstated:.3} m"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn run_residual_or(_dir: &std::path::Path, run: impl Fn() -> CmlResult) -> f64 {
    skew_residual(&run())
}

/// Detection under two gain laws the front end was not tuned to (TVG 15·log r: targets
/// fall as r^−1.25; TVG 35·log r: the seabed brightens with range): false returns per
/// frame and the detection rate of far targets (beyond 60 % of the range), for the paper's
/// global levels (97 % / 99 %), absolute levels (100 / 140) and range-normalised levels.
#[test]
fn range_levels_survive_a_different_gain_law() {
    use vigil::frontend::{FrontEndParams, Level};
    use vigil::sonar::{blob_features, BlobOptions};
    let modes: [(&str, FrontEndParams); 3] = [
        (
            "global 97%/99%",
            FrontEndParams {
                median: 3,
                ..Default::default()
            },
        ),
        (
            "global 100/140",
            FrontEndParams {
                median: 3,
                low: Level::Absolute(100),
                high: Level::Absolute(140),
                ..Default::default()
            },
        ),
        (
            "range (default)",
            FrontEndParams {
                median: 3,
                detection: Detection::parse("range").unwrap(),
                ..Default::default()
            },
        ),
    ];
    let mut results = HashMap::new();
    for tvg in [15.0, 35.0] {
        for seed in [21u64, 22] {
            let mut c = IndepConfig::multibeam(seed);
            c.tvg_k = tvg;
            c.frames = 12;
            c.clutter_per_frame = 0.0;
            let seq = sonar_indep::simulate(&c);
            let g = vigil::sonar::Geometry::Polar(c.polar());
            let motion = sonar_indep::Motion::new(&c);
            for (name, p) in &modes {
                let e = results
                    .entry((tvg as i64, *name))
                    .or_insert((0usize, 0usize, 0usize, 0usize));
                for (meta, img, info) in &seq.frames {
                    let out = vigil::cpu::frontend::run(img, p, Readback::default()).unwrap();
                    let blobs = blob_features(
                        &out.components,
                        &g,
                        BlobOptions {
                            drop_border: true,
                            min_area: 3,
                        },
                    );
                    let pose = motion.at(meta.time);
                    let heads: Vec<([f64; 2], f64)> = c
                        .cylinders
                        .iter()
                        .map(|cy| (vigil::sonar::sim::to_head(pose, [cy.x, cy.y]), cy.radius))
                        .collect();
                    let near = |b: [f64; 2], h: [f64; 2], r: f64| {
                        (b[0] - h[0]).hypot(b[1] - h[1]) <= r + 0.4
                    };
                    e.0 += blobs
                        .iter()
                        .filter(|b| !heads.iter().any(|(h, r)| near(b.pos, *h, *r)))
                        .count();
                    for &ci in &info.detected {
                        let (h, r) = heads[ci];
                        let (rng, brg) = (h[0].hypot(h[1]), h[1].atan2(h[0]));
                        if rng > 0.6 * c.range_max
                            && rng < c.range_max - 0.5
                            && brg.abs() < 0.5 * c.span - 4f64.to_radians()
                        {
                            e.2 += 1;
                            if blobs.iter().any(|b| near(b.pos, h, r)) {
                                e.3 += 1;
                            }
                        }
                    }
                    e.1 += 1;
                }
            }
        }
    }
    let mut keys: Vec<_> = results.keys().cloned().collect();
    keys.sort();
    for k in &keys {
        let (fa, frames, far, far_hit) = results[k];
        println!(
            "TVG {}·log r, {}: {:.2} false returns/frame, far targets detected {}/{} ({:.2})",
            k.0,
            k.1,
            fa as f64 / frames as f64,
            far_hit,
            far,
            far_hit as f64 / far.max(1) as f64
        );
    }
    let rate = |tvg: i64, m: &str| {
        let (_, _, far, hit) = results[&(tvg, m)];
        assert!(far >= 20, "too few far targets ({far}) for a rate");
        hit as f64 / far as f64
    };
    let false_rate = |tvg: i64, m: &str| {
        let (fa, frames, _, _) = results[&(tvg, m)];
        fa as f64 / frames as f64
    };
    let (g, a, r) = ("global 97%/99%", "global 100/140", "range (default)");
    // Range-normalised levels find the far targets under both gain laws …
    assert!(rate(15, r) >= 0.85 && rate(35, r) >= 0.85);
    // … where the global percentile loses them to the bright near range (TVG 15) and
    // floods the bright far range with speckle (TVG 35), and absolute levels lose them.
    assert!(rate(15, g) <= 0.1 && rate(15, a) <= 0.1 && rate(35, a) <= 0.3);
    assert!(false_rate(35, g) >= 5.0 && false_rate(35, r) <= 0.5);
    assert!(false_rate(15, r) <= 2.0);
}

/// `lateral_velocity_sigma` (sequence.toml): read and validated by key, and the
/// non-holonomic pseudo-measurement it turns on holds the heading while one cylinder is in
/// view (mechanical seed 16: both cylinders in view until frame 16, then one; without it
/// the heading drifts with the unobservable yaw rate, then a spurious target locks it 40°
/// off).
#[test]
fn lateral_velocity_constraint_holds_heading_with_one_target_in_view() {
    let d = tmp("lat");
    let mut c = IndepConfig::mechanical(16);
    c.frames = 2;
    sonar_indep::write(&c, &d, "");
    let s = SequenceSettings::load(&d).unwrap().unwrap();
    let mut p = CmlParams::for_images();
    p.apply_settings(&s).unwrap();
    assert_eq!(p.lateral_velocity_sigma, Some(0.2 * c.speed));
    let bad = SequenceSettings {
        lateral_velocity_sigma: Some(-0.1),
        ..s
    };
    let e = CmlParams::for_images().apply_settings(&bad).unwrap_err();
    assert!(e.contains("lateral_velocity_sigma"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
    let cfg = IndepConfig::mechanical(16);
    let (with, travelled) = run_indep(&cfg, "lat16", DETECTION);
    let without = {
        let dir = tmp("lat16-off");
        sonar_indep::write(&cfg, &dir, DETECTION);
        let seq = SonarSequence::open(&dir).unwrap();
        let mut p = CmlParams::for_images();
        p.apply_settings(&SequenceSettings::load(&dir).unwrap().unwrap())
            .unwrap();
        p.lateral_velocity_sigma = None;
        let fp = p.frontend;
        let r = run_sequence(
            &seq,
            &p,
            |img| vigil::cpu::frontend::run(img, &fp, Readback::default()),
            |_| {},
        )
        .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        r
    };
    let (a, b) = (score(16, &with, travelled), score(16, &without, travelled));
    println!(
        "seed 16: with the lateral constraint {:.1} % / {:.1}°, without {:.1} % / {:.1}°",
        100.0 * a.final_error / travelled,
        a.heading_error.to_degrees(),
        100.0 * b.final_error / travelled,
        b.heading_error.to_degrees()
    );
    // measured: 3.7 % / 4.4° with, 60.1 % / 39.9° without
    assert!(a.heading_error < 8f64.to_radians() && a.final_error < 0.06 * travelled);
    assert!(b.heading_error > 2.0 * a.heading_error);
}
