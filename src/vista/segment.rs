//! Segmentation of one stereo frame (SPEC 2.2–2.3): log-polar fovea of the image and its
//! disparity map ([`crate::vista::fovea`]) → affinity graph over the sectors
//! ([`crate::vista::graph`]) → k-partition by recursive minimum cut
//! ([`crate::vista::partition`]) → a region map in the image and per-region statistics.
//! The library function behind `vigil stereo segment`.
//!
//! # Region statistics ([`RegionRow`], the columns of [`Segmentation::csv`])
//! | column | meaning |
//! |---|---|
//! | `region` | region id, `0..k`, numbered by smallest sector index |
//! | `sectors` | sectors in the region |
//! | `pixels` | image pixels mapped to those sectors |
//! | `mean_intensity` | mean of the sector intensities (grey levels) |
//! | `disparity_sectors` | sectors with a valid disparity |
//! | `disparity_mean`, `disparity_std` | mean and population std. dev. of the valid sector disparities (px; empty when none) |
//! | `disparity_median` | lower median of the valid sector disparities (px) |
//! | `disparity_min`, `disparity_max` | range of the valid sector disparities (px) |
//! | `centroid_x`, `centroid_y` | centroid of the region's pixels in the image (sector centres when it has none) |
//! | `ring_min`, `ring_max` | innermost and outermost ring of the region |
//! | `boundary_weight` | total affinity of the graph edges leaving the region |

use crate::gpu::Exec;
use crate::image::{Gray8, GrayF32};
use crate::vista::fovea::{Fovea, FoveaError, Foveator, LogPolarGeometry, LogPolarTables, Stat};
use crate::vista::graph::{AffinityGraph, AffinityParams, GraphError};
use crate::vista::partition::{
    region_stats, Partition, PartitionMode, PartitionParams, Partitioner,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Errors of the segmentation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SegmentError {
    /// The foveation failed (bad geometry or image sizes).
    #[error("foveation: {0}")]
    Fovea(FoveaError),
    /// The affinity graph or its partition failed (bad parameters or fovea).
    #[error("segmentation graph: {0}")]
    Graph(GraphError),
    /// An output file could not be written.
    #[error("{path}: cannot write: {reason}")]
    Write {
        /// The file that could not be written.
        path: PathBuf,
        /// The I/O error, as text.
        reason: String,
    },
}

impl From<FoveaError> for SegmentError {
    fn from(e: FoveaError) -> Self {
        SegmentError::Fovea(e)
    }
}

impl From<GraphError> for SegmentError {
    fn from(e: GraphError) -> Self {
        SegmentError::Graph(e)
    }
}

/// Everything that shapes a segmentation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentParams {
    /// The log-polar grid the frame is foveated onto.
    pub geometry: LogPolarGeometry,
    /// How each sector pools the intensity and disparity of its pixels.
    pub stat: Stat,
    /// Affinity (edge weight) of neighbouring sectors.
    pub affinity: AffinityParams,
    /// How the affinity graph is cut into regions.
    pub partition: PartitionParams,
}

impl Default for SegmentParams {
    /// 64 × 128 fovea (median), affinity σ_I = 10 grey levels and σ_d = 1 px, k = 8
    /// regions of at least 64 sectors, fast mode (on the Aloe pair these follow the
    /// leaves; smaller minimum sizes let the cut slice off slivers).
    fn default() -> Self {
        Self {
            geometry: LogPolarGeometry::default(),
            stat: Stat::Median,
            affinity: AffinityParams {
                sigma_i: 10.0,
                sigma_d: 1.0,
                ..AffinityParams::default()
            },
            partition: PartitionParams {
                k: Some(8),
                max_cut: None,
                min_region: 64,
                mode: PartitionMode::Fast,
            },
        }
    }
}

/// One row of the region table (see the module docs for the columns).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RegionRow {
    /// Region id, `0..k`, numbered by smallest sector index.
    pub region: u32,
    /// Sectors in the region.
    pub sectors: usize,
    /// Image pixels mapped to those sectors.
    pub pixels: u64,
    /// Mean of the sector intensities (grey levels).
    pub mean_intensity: f64,
    /// Sectors with a valid disparity.
    pub disparity_sectors: usize,
    /// Mean of the valid sector disparities (px; NaN when none).
    pub disparity_mean: f64,
    /// Population standard deviation of the valid sector disparities (px; NaN when none).
    pub disparity_std: f64,
    /// Lower median of the valid sector disparities (px; NaN when none).
    pub disparity_median: f64,
    /// Smallest valid sector disparity (px; NaN when none).
    pub disparity_min: f64,
    /// Largest valid sector disparity (px; NaN when none).
    pub disparity_max: f64,
    /// Centroid x of the region's pixels in the image (px; of its sector centres when it has no pixels).
    pub centroid_x: f64,
    /// Centroid y of the region's pixels in the image (px; of its sector centres when it has no pixels).
    pub centroid_y: f64,
    /// Innermost ring of the region.
    pub ring_min: usize,
    /// Outermost ring of the region.
    pub ring_max: usize,
    /// Total affinity of the graph edges leaving the region.
    pub boundary_weight: f64,
}

/// Wall time of each stage (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct SegmentTiming {
    /// Foveation (ms).
    pub fovea_ms: f64,
    /// Building the affinity graph (ms).
    pub graph_ms: f64,
    /// Partitioning the graph (ms).
    pub partition_ms: f64,
    /// Region statistics (ms).
    pub stats_ms: f64,
}

/// A segmented frame.
#[derive(Clone, Debug)]
pub struct Segmentation {
    /// The log-polar tables the frame was foveated with.
    pub tables: Arc<LogPolarTables>,
    /// The foveated image and disparity.
    pub fovea: Fovea,
    /// The partition of the sectors into regions.
    pub partition: Partition,
    /// Per-region statistics, in region order.
    pub regions: Vec<RegionRow>,
    /// Wall time of each stage.
    pub timing: SegmentTiming,
}

/// The CSV header of [`Segmentation::csv`].
pub const CSV_HEADER: &str = "region,sectors,pixels,mean_intensity,disparity_sectors,disparity_mean,disparity_std,disparity_median,disparity_min,disparity_max,centroid_x,centroid_y,ring_min,ring_max,boundary_weight";

/// Region label of pixels outside the log-polar grid in [`Segmentation::region_map`].
pub const NO_REGION: u32 = u32::MAX;

impl Segmentation {
    /// Region label per image pixel ([`NO_REGION`] outside the grid).
    pub fn region_map(&self) -> Vec<u32> {
        self.tables.inverse(&self.partition.labels, NO_REGION)
    }

    /// The region map coloured with `crate::draw::palette` (black outside the grid),
    /// RGB8, image size.
    pub fn region_map_rgb(&self) -> Vec<u8> {
        let mut rgb = Vec::with_capacity(self.tables.width * self.tables.height * 3);
        for l in self.region_map() {
            let c = if l == NO_REGION {
                crate::draw::BLACK
            } else {
                crate::draw::palette(l as usize)
            };
            rgb.extend_from_slice(&c);
        }
        rgb
    }

    /// The region table as CSV ([`CSV_HEADER`] + one line per region; an undefined
    /// statistic is an empty field).
    pub fn csv(&self) -> String {
        let f = |v: f64| {
            if v.is_finite() {
                format!("{v:.4}")
            } else {
                String::new()
            }
        };
        let mut s = String::from(CSV_HEADER);
        s.push('\n');
        for r in &self.regions {
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                r.region,
                r.sectors,
                r.pixels,
                f(r.mean_intensity),
                r.disparity_sectors,
                f(r.disparity_mean),
                f(r.disparity_std),
                f(r.disparity_median),
                f(r.disparity_min),
                f(r.disparity_max),
                f(r.centroid_x),
                f(r.centroid_y),
                r.ring_min,
                r.ring_max,
                f(r.boundary_weight),
            ));
        }
        s
    }

    /// Writes `fovea_intensity.png` and `fovea_disparity.png` (the fovea mapped back to the
    /// image), `cortical.png` (rings × wedges), `regions.png` (the coloured region map) and
    /// `regions.csv` into `dir` (created). Returns the paths written.
    pub fn write_outputs(&self, dir: &Path) -> Result<Vec<PathBuf>, SegmentError> {
        let werr = |path: &Path, e: &dyn std::fmt::Display| SegmentError::Write {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| werr(dir, &e))?;
        let t = &self.tables;
        let mut out = Vec::new();
        let p = dir.join("fovea_intensity.png");
        self.fovea
            .intensity_image(t)
            .save(&p)
            .map_err(|e| werr(&p, &e))?;
        out.push(p);
        let p = dir.join("fovea_disparity.png");
        self.fovea
            .disparity_image(t, None)
            .save(&p)
            .map_err(|e| werr(&p, &e))?;
        out.push(p);
        let p = dir.join("cortical.png");
        self.fovea
            .cortical_image()
            .save(&p)
            .map_err(|e| werr(&p, &e))?;
        out.push(p);
        let p = dir.join("regions.png");
        crate::image::save_rgb(&p, t.width, t.height, &self.region_map_rgb())
            .map_err(|e| werr(&p, &e))?;
        out.push(p);
        let p = dir.join("regions.csv");
        crate::output::write_bytes(&p, self.csv().as_bytes()).map_err(|e| werr(&p, &e.reason()))?;
        out.push(p);
        Ok(out)
    }
}

/// Per-region statistics of a partition of a fovea (see the module docs).
pub fn region_rows(
    tables: &LogPolarTables,
    fovea: &Fovea,
    partition: &Partition,
) -> Result<Vec<RegionRow>, SegmentError> {
    let stats = region_stats(&partition.labels, &fovea.intensity, &fovea.disparity)?;
    let k = partition.regions.len().max(stats.len());
    let mut pixels = vec![0u64; k];
    let mut sx = vec![0f64; k];
    let mut sy = vec![0f64; k];
    let w = tables.width;
    for (p, &s) in tables.sector_of_pixel.iter().enumerate() {
        if s != crate::vista::fovea::NO_SECTOR {
            let l = partition.labels[s as usize] as usize;
            pixels[l] += 1;
            sx[l] += (p % w) as f64 + 0.5;
            sy[l] += (p / w) as f64 + 0.5;
        }
    }
    let mut ring_min = vec![usize::MAX; k];
    let mut ring_max = vec![0usize; k];
    let mut centre_sum = vec![(0f64, 0f64); k];
    let mut disp: Vec<Vec<f32>> = vec![Vec::new(); k];
    for (s, &l) in partition.labels.iter().enumerate() {
        let l = l as usize;
        let ring = s / tables.wedges;
        ring_min[l] = ring_min[l].min(ring);
        ring_max[l] = ring_max[l].max(ring);
        let (cx, cy) = tables.sector_centre(s);
        centre_sum[l].0 += cx;
        centre_sum[l].1 += cy;
        if !fovea.disparity[s].is_nan() {
            disp[l].push(fovea.disparity[s]);
        }
    }
    let mut rows = Vec::with_capacity(k);
    for (l, st) in stats.iter().enumerate() {
        let d = &mut disp[l];
        d.sort_by(|a, b| a.total_cmp(b));
        let (cx, cy) = if pixels[l] > 0 {
            (sx[l] / pixels[l] as f64, sy[l] / pixels[l] as f64)
        } else {
            let n = st.size.max(1) as f64;
            (centre_sum[l].0 / n, centre_sum[l].1 / n)
        };
        rows.push(RegionRow {
            region: l as u32,
            sectors: st.size,
            pixels: pixels[l],
            mean_intensity: st.mean_intensity,
            disparity_sectors: st.disparity_count,
            disparity_mean: st.disparity_mean,
            disparity_std: st.disparity_std,
            disparity_median: if d.is_empty() {
                f64::NAN
            } else {
                d[(d.len() - 1) / 2] as f64
            },
            disparity_min: st.disparity_min,
            disparity_max: st.disparity_max,
            centroid_x: cx,
            centroid_y: cy,
            ring_min: ring_min[l],
            ring_max: ring_max[l],
            boundary_weight: partition
                .regions
                .get(l)
                .map_or(f64::NAN, |r| r.boundary_weight),
        });
    }
    Ok(rows)
}

/// Segments frames; holds scratch only (foveator with its tables and GPU buffers,
/// partitioner).
pub struct Segmenter {
    foveator: Foveator,
    partitioner: Partitioner,
}

impl Segmenter {
    /// A segmenter whose foveation runs on `exec` (GPU, or the CPU twin).
    pub fn new(exec: &Exec) -> Self {
        Self {
            foveator: Foveator::new(exec),
            partitioner: Partitioner::new(),
        }
    }

    /// Where the foveation runs.
    pub fn describe(&self) -> String {
        self.foveator.describe()
    }

    /// Segments `image` with its `disparity` map (same size; NaN, ±∞ or negative =
    /// invalid, as in [`crate::vista::fovea`]).
    pub fn segment(
        &mut self,
        image: &Gray8,
        disparity: &GrayF32,
        p: &SegmentParams,
    ) -> Result<Segmentation, SegmentError> {
        let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        let t0 = Instant::now();
        let fovea = self
            .foveator
            .foveate(image, disparity, &p.geometry, p.stat)?;
        let tables = self
            .foveator
            .tables(image.width, image.height, &p.geometry)?;
        self.segment_fovea(tables, fovea, p, ms(t0))
    }

    /// The foveator (its tables, and the foveation of frames whose fovea is computed
    /// elsewhere, e.g. on a resident GPU frame).
    pub fn foveator_mut(&mut self) -> &mut Foveator {
        &mut self.foveator
    }

    /// [`Self::segment`] from a fovea already computed over `tables` (`fovea_ms`: its time).
    pub fn segment_fovea(
        &mut self,
        tables: Arc<LogPolarTables>,
        mut fovea: Fovea,
        p: &SegmentParams,
        fovea_ms: f64,
    ) -> Result<Segmentation, SegmentError> {
        let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
        let t0 = Instant::now();
        // A fovea moved off the image centre has sectors off the image, sampled at the
        // border pixel: their disparity is not theirs.
        let (w, h) = (tables.width as f64, tables.height as f64);
        for (s, d) in fovea.disparity.iter_mut().enumerate() {
            if fovea.counts[s] == 0 {
                let (x, y) = tables.sector_centre(s);
                if !(x >= 0.0 && y >= 0.0 && x <= w && y <= h) {
                    *d = f32::NAN;
                }
            }
        }
        let fovea_ms = fovea_ms + ms(t0);
        let t1 = Instant::now();
        let graph = AffinityGraph::build(
            fovea.rings,
            fovea.wedges,
            &fovea.intensity,
            &fovea.disparity,
            &p.affinity,
        )?;
        let graph_ms = ms(t1);
        let t2 = Instant::now();
        let partition = self.partitioner.run(&graph.graph, &p.partition)?;
        let partition_ms = ms(t2);
        let t3 = Instant::now();
        let regions = region_rows(&tables, &fovea, &partition)?;
        let stats_ms = ms(t3);
        Ok(Segmentation {
            tables,
            fovea,
            partition,
            regions,
            timing: SegmentTiming {
                fovea_ms,
                graph_ms,
                partition_ms,
                stats_ms,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vista::fovea::synthetic_scene;

    fn params(k: usize) -> SegmentParams {
        SegmentParams {
            geometry: LogPolarGeometry::new(16, 32),
            partition: PartitionParams {
                k: Some(k),
                max_cut: None,
                min_region: 4,
                mode: PartitionMode::Fast,
            },
            ..Default::default()
        }
    }

    /// Two halves with different disparity: the 2-partition splits them.
    #[test]
    fn two_depths_make_two_regions() {
        let (w, h) = (96, 96);
        let mut img = Gray8::new(w, h).unwrap();
        let mut disp = GrayF32::new(w, h).unwrap();
        for y in 0..h {
            for x in 0..w {
                let right = x >= w / 2;
                img.set(x, y, if right { 60 } else { 180 });
                disp.set(x, y, if right { 30.0 } else { 4.0 });
            }
        }
        let mut s = Segmenter::new(&Exec::Cpu);
        let seg = s.segment(&img, &disp, &params(2)).unwrap();
        assert_eq!(seg.regions.len(), 2);
        let map = seg.region_map();
        // Pixels well inside each half carry one label each, different ones.
        let (a, b) = (map[48 * w + 20], map[48 * w + 76]);
        assert_ne!(a, b);
        assert_ne!(a, NO_REGION);
        let ra = &seg.regions[a as usize];
        let rb = &seg.regions[b as usize];
        assert_eq!(ra.disparity_median, 4.0);
        assert_eq!(rb.disparity_median, 30.0);
        assert_eq!(ra.mean_intensity, 180.0);
        assert!(ra.centroid_x < 48.0 && rb.centroid_x > 48.0);
        assert_eq!(
            seg.regions.iter().map(|r| r.sectors).sum::<usize>(),
            16 * 32
        );
        let csv = seg.csv();
        assert_eq!(csv.lines().count(), 3);
        assert!(csv.starts_with(CSV_HEADER));
    }

    #[test]
    fn k_larger_than_the_grid_is_an_error() {
        let (img, disp) = synthetic_scene(64, 48, 2, 1);
        let mut s = Segmenter::new(&Exec::Cpu);
        let mut p = params(2);
        p.geometry = LogPolarGeometry::new(2, 4);
        p.partition.k = Some(9);
        let e = s.segment(&img, &disp, &p).unwrap_err().to_string();
        assert!(e.contains("k = 9") && e.contains("8 nodes"), "{e}");
    }

    #[test]
    fn outputs_are_written() {
        let (img, disp) = synthetic_scene(80, 60, 3, 2);
        let mut s = Segmenter::new(&Exec::Cpu);
        let seg = s.segment(&img, &disp, &params(4)).unwrap();
        let dir = std::env::temp_dir().join(format!("vigil-segment-{}", std::process::id()));
        let files = seg.write_outputs(&dir).unwrap();
        assert_eq!(files.len(), 5);
        for f in &files {
            assert!(std::fs::metadata(f).unwrap().len() > 0, "{}", f.display());
        }
        let rgb = seg.region_map_rgb();
        assert_eq!(rgb.len(), 80 * 60 * 3);
    }
}
