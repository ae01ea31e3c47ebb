//! Streaming CML: the per-frame part of [`run_sequence`](crate::pipeline::cml::run_sequence) as a step API, for hosts that
//! receive sonar frames one at a time (the Python `vigil.Cml`, a robot process).
//!
//! A stream is built from the run parameters and a frame *template* (the sidecar metadata:
//! geometry, sweep, scan duration) that every frame shares; each [`CmlStream::step`](crate::pipeline::cml::stream::CmlStream::step) gets the
//! front-end output of one image, its time (the sidecar `time` of that frame) and optional
//! odometry. [`CmlStream::finish`](crate::pipeline::cml::stream::CmlStream::finish) flushes the associator and gives the same [`CmlResult`] as
//! `run_sequence` over those frames (same map, trajectory, innovations, associations; a test
//! checks it on a simulated sequence), with two documented differences:
//!
//! - gaps are decided causally: frame `i` follows a gap when the interval before it is more
//!   than 3× the median of the intervals seen so far (from the third frame on); the folder
//!   form uses the median of all intervals. Both agree on evenly timed sequences.
//! - plot frames (the mosaic): every frame is kept up to 200; beyond that the kept set is
//!   halved whenever it exceeds 400 (the folder form keeps every ⌈n/200⌉-th frame), so
//!   `mosaic.png` matches the folder form for up to 200 frames.
//!
//! The front end is the caller's (GPU or CPU), as for `run_sequence`: this module holds no
//! GPU state.

use super::{
    blob_features, fov_of, frame_observations, shrink, AssociationStage, CmlError, CmlParams,
    CmlResult, CmlStageTiming, FrameInput, FrameRecord, SkippedFrame,
};
use crate::frontend::FrontEndOutput;
use crate::image::Gray8;
use crate::slam::{Odometry, StochasticMap};
use crate::sonar::frame::{FrameMeta, Geometry, SonarTruth};
use std::path::PathBuf;
use std::time::Instant;

/// Plot frames kept before thinning (see the module docs).
const KEEP_ALL_IMAGES: usize = 200;

/// A CML run fed one frame at a time.
pub struct CmlStream {
    params: CmlParams,
    template: FrameMeta,
    truth: Option<SonarTruth>,
    stage: Option<AssociationStage>,
    times: Vec<f64>,
    dts: Vec<f64>,
    gaps: Vec<usize>,
    images: Vec<(usize, Geometry, Gray8, [f64; 3])>,
    timing: CmlStageTiming,
    started: Option<Instant>,
}

impl CmlStream {
    /// A stream with parameters `params` (validated here), frames shaped like `template`
    /// (its `time` is replaced by each step's) and optional ground truth for the scores.
    pub fn new(
        params: CmlParams,
        template: FrameMeta,
        truth: Option<SonarTruth>,
    ) -> Result<Self, CmlError> {
        params.validate().map_err(CmlError::Param)?;
        params.check_for_images().map_err(CmlError::Param)?;
        params
            .frontend
            .validate()
            .map_err(|e| CmlError::Param(e.to_string()))?;
        Ok(Self {
            params,
            template,
            truth,
            stage: None,
            times: Vec::new(),
            dts: Vec::new(),
            gaps: Vec::new(),
            images: Vec::new(),
            timing: CmlStageTiming::default(),
            started: None,
        })
    }

    /// The run parameters.
    pub fn params(&self) -> &CmlParams {
        &self.params
    }

    /// The frame template (geometry, sweep, scan duration).
    pub fn template(&self) -> &FrameMeta {
        &self.template
    }

    /// Frames stepped so far.
    pub fn len(&self) -> usize {
        self.times.len()
    }

    /// Whether no frame was stepped yet.
    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Time of the last frame stepped.
    pub fn last_time(&self) -> Option<f64> {
        self.times.last().copied()
    }

    /// The current map (the most probable hypothesis; `None` before the first frame).
    pub fn map(&self) -> Option<&StochasticMap> {
        self.stage.as_ref().map(|b| b.assoc.map())
    }

    /// Frame indices that followed a gap.
    pub fn gaps(&self) -> &[usize] {
        &self.gaps
    }

    /// One frame: `out` is the front end's output on `image` (kept for the mosaic), `time`
    /// the frame's sidecar time (s, strictly increasing), `odometry` the motion since the
    /// previous frame (vehicle frame), if known. Returns the frame's record.
    pub fn step(
        &mut self,
        out: &FrontEndOutput,
        image: Option<Gray8>,
        time: f64,
        odometry: Option<Odometry>,
    ) -> Result<&FrameRecord, CmlError> {
        let t_step = Instant::now();
        let i = self.times.len();
        let bad = |reason: String| CmlError::Input {
            path: PathBuf::from("stream"),
            reason: format!("frame {i}: {reason}"),
        };
        if !time.is_finite() {
            return Err(bad(format!("time {time} is not a finite number")));
        }
        if let Some(&prev) = self.times.last() {
            if time <= prev {
                return Err(bad(format!(
                    "time {time} s is not after {prev} s (frames must be in time order)"
                )));
            }
        }
        let g = self.template.geometry;
        if out.width != g.width() || out.height != g.height() {
            return Err(bad(format!(
                "image is {}x{} but the geometry is {}x{}",
                out.width,
                out.height,
                g.width(),
                g.height()
            )));
        }
        if let Some(o) = &odometry {
            o.validate().map_err(|e| bad(format!("odometry: {e}")))?;
        }
        let mut m = self.template.clone();
        m.time = time;
        let params = &self.params;
        if self.stage.is_none() {
            let dt0 = m.time + 0.5 * m.scan_duration - params.start_time.unwrap_or(m.time);
            self.stage = Some(AssociationStage::new(
                params,
                self.truth.clone(),
                Some(&fov_of(&g)),
                dt0,
            )?);
            self.started = Some(t_step);
        }
        let Some(stage) = self.stage.as_mut() else {
            return Err(bad("the back end did not start".into()));
        };
        // Gap: the interval before this frame is more than 3x the median interval so far.
        let mut gap = false;
        if let Some(&prev) = self.times.last() {
            self.dts.push(time - prev);
            if self.dts.len() >= 2 {
                let mut s = self.dts.clone();
                s.sort_by(|a, b| a.total_cmp(b));
                gap = time - prev > 3.0 * s[s.len() / 2];
            }
        }
        if gap {
            self.gaps.push(i);
        }
        self.times.push(time);
        let t2 = Instant::now();
        // As in run_sequence, frame by frame.
        let blobs = blob_features(&out.components, &g, params.blobs);
        let t_ref = m.time + 0.5 * m.scan_duration;
        let (obs, truth_labels, truncated) =
            frame_observations(&blobs, &m, &stage.vehicle(), self.truth.as_ref(), params);
        self.timing.features += t2.elapsed().as_secs_f64();
        stage.step(
            FrameInput {
                truncated,
                t: t_ref,
                obs,
                truth_labels,
                fov: Some(shrink(fov_of(&g), params.fov_margin)),
                odometry,
            },
            gap,
        )?;
        let k = stage.frames.len() - 1;
        if let Some(img) = image {
            let s = stage.frames[k].state;
            self.images.push((k, g, img, [s[0], s[1], s[2]]));
            if k >= KEEP_ALL_IMAGES && self.images.len() > 2 * KEEP_ALL_IMAGES {
                let mut n = 0;
                self.images.retain(|_| {
                    n += 1;
                    n % 2 == 1
                });
            }
        }
        Ok(&stage.frames[k])
    }

    /// Adds front-end / load time measured by the caller (for the summary's timing).
    pub fn add_frontend_time(&mut self, load_s: f64, frontend_s: f64) {
        self.timing.load += load_s;
        self.timing.frontend += frontend_s;
    }

    /// Flushes the associator and returns the run (as [`super::run_sequence`] would);
    /// `skipped` lists frames the caller could not use.
    pub fn finish(self, skipped: Vec<SkippedFrame>) -> Result<CmlResult, CmlError> {
        let Some(stage) = self.stage else {
            return Err(CmlError::Input {
                path: PathBuf::from("stream"),
                reason: "no frame was stepped".into(),
            });
        };
        let mut r = stage.finish(&self.params)?;
        let mut images = self.images;
        for (k, _, _, pose) in &mut images {
            if let Some(f) = r.frames.get(*k) {
                *pose = [f.state[0], f.state[1], f.state[2]];
            }
        }
        let mut timing = self.timing;
        timing.track = r.timing.track;
        timing.total = self
            .started
            .map_or(0.0, |t| t.elapsed().as_secs_f64())
            .max(timing.track);
        r.timing = timing;
        r.gaps = self.gaps;
        r.images = images;
        r.skipped = skipped;
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::cml_io::load_sequence_config;
    use crate::app::cml_io::{associations_csv, innovations_csv, map_json, trajectory_csv};
    use crate::frontend::{FrontEnd, Readback};
    use crate::gpu::Exec;
    use crate::pipeline::cml::run_sequence;
    use crate::sonar::SonarSequence;
    use std::path::Path;

    fn params_of(dir: &Path) -> CmlParams {
        let (settings, cfg) = load_sequence_config(dir).unwrap();
        let mut p = CmlParams::default();
        if let Some(s) = &settings {
            p.apply_settings(s).unwrap();
        }
        p.apply_config(&cfg).unwrap();
        p
    }

    /// The stream over the bundled tank sequence gives the folder form's outputs exactly.
    #[test]
    fn stream_matches_run_sequence_on_the_tank_sequence() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sonar/sim_tank");
        let seq = SonarSequence::open(&dir).unwrap();
        let p = params_of(&dir);
        let exec = Exec::Cpu;
        let mut fe = FrontEnd::new(&exec);
        let fp = p.frontend;
        let want = run_sequence(
            &seq,
            &p,
            |img| fe.run(img, &fp, Readback::default()),
            |_| {},
        )
        .unwrap();
        let mut s = CmlStream::new(p.clone(), seq.frames[0].1.clone(), seq.truth.clone()).unwrap();
        for i in 0..seq.len() {
            let f = seq.frame(i).unwrap();
            let out = fe.run(&f.image, &fp, Readback::default()).unwrap();
            let rec = s.step(&out, Some(f.image), f.meta.time, None).unwrap();
            assert_eq!(rec.index, i);
        }
        assert!(s.map().is_some());
        let got = s.finish(Vec::new()).unwrap();
        assert_eq!(got.frames.len(), want.frames.len());
        assert_eq!(map_json(&got), map_json(&want));
        assert_eq!(trajectory_csv(&got), trajectory_csv(&want));
        assert_eq!(innovations_csv(&got), innovations_csv(&want));
        assert_eq!(associations_csv(&got), associations_csv(&want));
        assert_eq!(got.images.len(), want.images.len());
        assert_eq!(got.gaps, want.gaps);
    }

    #[test]
    fn stream_refuses_out_of_order_times_and_wrong_sizes() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/sonar/sim_tank");
        let seq = SonarSequence::open(&dir).unwrap();
        let p = params_of(&dir);
        let mut fe = FrontEnd::new(&Exec::Cpu);
        let f = seq.frame(0).unwrap();
        let out = fe.run(&f.image, &p.frontend, Readback::default()).unwrap();
        let mut s = CmlStream::new(p.clone(), seq.frames[0].1.clone(), None).unwrap();
        s.step(&out, None, 1.0, None).unwrap();
        let e = s.step(&out, None, 1.0, None).unwrap_err().to_string();
        assert!(e.contains("frame 1") && e.contains("not after"), "{e}");
        let e = s.step(&out, None, f64::NAN, None).unwrap_err().to_string();
        assert!(e.contains("not a finite number"), "{e}");
        let small = Gray8::new(8, 8).unwrap();
        let out2 = fe.run(&small, &p.frontend, Readback::default()).unwrap();
        let e = s.step(&out2, None, 2.0, None).unwrap_err().to_string();
        assert!(e.contains("8x8") && e.contains("geometry"), "{e}");
        assert_eq!(s.len(), 1);
        let empty = CmlStream::new(p, seq.frames[0].1.clone(), None).unwrap();
        assert!(empty.finish(Vec::new()).is_err());
    }
}
