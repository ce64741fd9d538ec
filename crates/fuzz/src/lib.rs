//! Fuzzing every reader a user can point at a file, on stable Rust.
//!
//! Each [`Reader`] writes an input where the real reader expects its file and calls it, so the
//! code under test is exactly the product's path-based reader. [`mutate`] derives inputs from
//! a small seed corpus (written by [`write_seed_corpus`], kept in `fuzz/corpus/`) by byte and
//! number-token mutations and splices; it has no coverage feedback (cargo-fuzz needs a nightly
//! toolchain this project cannot fetch), so it is a structure-aware random search. A run counts
//! executions, panics (caught and saved), slow inputs (hangs) and the peak resident memory.

mod mutate;

pub use mutate::mutate;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A reader under test.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reader {
    /// `G2oGraph::read` and `to_factor_graph`.
    G2o,
    /// `read_seq` (the `seq` layout's per-sequence JSON).
    SeqJson,
    /// `read_paper_split` (the paper layout's poses JSON).
    PaperJson,
    /// `SdfGrid::read_json`.
    SdfJson,
    /// `Manifest::read` (a dataset's table of contents).
    Manifest,
    /// `TransformNet::load` with a fuzzed `config.json`.
    TransformConfig,
    /// `KeypointAutoencoder::load` with a fuzzed `config.json`.
    AutoencoderConfig,
    /// `TransformNet::load` with fuzzed `model.safetensors`.
    Safetensors,
    /// `read_png`.
    Png,
    /// `ObjectDescription::read` (a paper-layout dataset's `object.json`).
    ObjectJson,
    /// `MeanStdImage::read` (a recording's `mean_std_img.json`).
    MeanStdJson,
    /// `GraphDataset::read` (the paper's estimator input).
    GraphJson,
    /// `read_push_log` and `track_log` (MIT Push JSON and push logs).
    PushLog,
    /// `touchtrack_ros::pushlog::read_push_log` (an MCAP recording: container, schemas, CDR).
    Mcap,
    /// The same on a ROS 1 bag (records, connection headers, ROS 1 serialization).
    RosBag,
}

impl Reader {
    /// Every reader.
    pub const ALL: [Reader; 15] = [
        Reader::G2o,
        Reader::SeqJson,
        Reader::PaperJson,
        Reader::SdfJson,
        Reader::Manifest,
        Reader::TransformConfig,
        Reader::AutoencoderConfig,
        Reader::Safetensors,
        Reader::Png,
        Reader::ObjectJson,
        Reader::MeanStdJson,
        Reader::GraphJson,
        Reader::PushLog,
        Reader::Mcap,
        Reader::RosBag,
    ];

    /// Its name on the command line and in the corpus.
    pub fn name(self) -> &'static str {
        match self {
            Reader::G2o => "g2o",
            Reader::SeqJson => "seq-json",
            Reader::PaperJson => "paper-json",
            Reader::SdfJson => "sdf-json",
            Reader::Manifest => "manifest",
            Reader::TransformConfig => "transform-config",
            Reader::AutoencoderConfig => "autoencoder-config",
            Reader::Safetensors => "safetensors",
            Reader::Png => "png",
            Reader::ObjectJson => "object-json",
            Reader::MeanStdJson => "mean-std-json",
            Reader::GraphJson => "graph-json",
            Reader::PushLog => "push-log",
            Reader::Mcap => "mcap",
            Reader::RosBag => "ros-bag",
        }
    }

    /// The reader called `name`.
    pub fn parse(name: &str) -> Option<Reader> {
        Reader::ALL.into_iter().find(|r| r.name() == name)
    }
}

/// A scratch folder laid out for every reader, with the fixed companions (weights, configs)
/// that the model readers need beside the fuzzed file.
pub struct Scratch {
    dir: tempfile::TempDir,
    corpus: PathBuf,
}

impl Scratch {
    /// A scratch folder using the fixed companions of `corpus`.
    pub fn new(corpus: &Path) -> anyhow::Result<Scratch> {
        let dir = tempfile::tempdir()?;
        for sub in [
            "seq/seq",
            "paper/test/episode_0000",
            "transform",
            "autoencoder",
            "weights",
        ] {
            std::fs::create_dir_all(dir.path().join(sub))?;
        }
        let s = Scratch {
            dir,
            corpus: corpus.to_path_buf(),
        };
        let fixed = s.corpus.join("fixed");
        std::fs::copy(
            fixed.join("transform.safetensors"),
            s.path("transform/model.safetensors"),
        )?;
        std::fs::copy(
            fixed.join("autoencoder.safetensors"),
            s.path("autoencoder/model.safetensors"),
        )?;
        std::fs::copy(fixed.join("transform.json"), s.path("weights/config.json"))?;
        Ok(s)
    }

    fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }

    /// Feeds `input` to `reader`; `Ok`/`Err` are both fine, only a panic is a finding.
    pub fn run(&self, reader: Reader, input: &[u8]) -> anyhow::Result<()> {
        let write = |rel: &str| -> anyhow::Result<PathBuf> {
            let p = self.path(rel);
            std::fs::write(&p, input)?;
            Ok(p)
        };
        match reader {
            Reader::G2o => {
                if let Ok(g) = touchtrack_graph::g2o::G2oGraph::read(&write("graph.g2o")?) {
                    let _ = g.to_factor_graph();
                }
            }
            Reader::SeqJson => {
                let _ = touchtrack_data::read_seq(&write("seq/seq/seq_0000.json")?);
            }
            Reader::PaperJson => {
                write("paper/test/episode_0000/poses2d_episode_0000.json")?;
                let _ = touchtrack_data::read_paper_split(&self.path("paper"), "test");
            }
            Reader::SdfJson => {
                if let Ok(g) = touchtrack_geometry::SdfGrid::read_json(&write("sdf.json")?) {
                    let _ = g.sample(&touchtrack_geometry::Vector2::new(0.01, -0.02));
                }
            }
            Reader::Manifest => {
                let _ = touchtrack_data::Manifest::read(&write("manifest.json")?);
                // The same manifest over a dataset folder: listing, duplicates, checksums.
                write("seq/manifest.json")?;
                let _ = touchtrack_data::read_seq_dataset_checked(&self.path("seq"));
                let _ = std::fs::remove_file(self.path("seq/manifest.json"));
            }
            Reader::TransformConfig => {
                write("transform/config.json")?;
                let _ =
                    touchtrack_learn::transform::TransformNet::load(&self.path("transform"), None);
            }
            Reader::AutoencoderConfig => {
                write("autoencoder/config.json")?;
                let _ = touchtrack_learn::autoencoder::KeypointAutoencoder::load(
                    &self.path("autoencoder"),
                );
            }
            Reader::Safetensors => {
                write("weights/model.safetensors")?;
                let _ =
                    touchtrack_learn::transform::TransformNet::load(&self.path("weights"), None);
            }
            Reader::Png => {
                let _ = touchtrack_data::read_png(&write("image.png")?);
            }
            Reader::ObjectJson => {
                if let Ok(f) = touchtrack_data::ObjectDescription::read(&write("object.json")?) {
                    let _ = f.shape();
                }
            }
            Reader::MeanStdJson => {
                let _ = touchtrack_data::MeanStdImage::read(&write("mean_std_img.json")?);
            }
            Reader::GraphJson => {
                let _ = touchtrack_data::GraphDataset::read(&write("graph.json")?);
            }
            Reader::Mcap => {
                let topics = touchtrack_ros::pushlog::Topics::written();
                let _ = touchtrack_ros::pushlog::read_push_log(&write("push.mcap")?, &topics);
            }
            Reader::RosBag => {
                let topics = touchtrack_ros::pushlog::Topics::written();
                let _ = touchtrack_ros::pushlog::read_push_log(&write("push.bag")?, &topics);
            }
            Reader::PushLog => {
                // Read, then track: the tracker must refuse what the reader lets through.
                if let Ok(log) = touchtrack_data::read_push_log(&write("push.json")?) {
                    let outline = log
                        .object
                        .as_ref()
                        .and_then(|o| o.outline().ok())
                        .unwrap_or_else(touchtrack_sim::push::mit_push_block);
                    let radius = log.probe_radius.unwrap_or(0.00475);
                    // The geometry checks run first, as `track-log` runs them.
                    let plausible = touchtrack_data::check_setup(&log, &outline, radius).is_ok();
                    let opts = touchtrack_track::pushlog::LogTrackOptions::new(outline, radius);
                    if plausible && log.tip.len() <= 5000 {
                        let _ = touchtrack_track::pushlog::track_log(&log, &opts);
                    }
                }
            }
        }
        Ok(())
    }
}

/// The seed inputs of `reader` in `corpus/<name>/`, sorted by name.
pub fn seeds(corpus: &Path, reader: Reader) -> anyhow::Result<Vec<Vec<u8>>> {
    let dir = corpus.join(reader.name());
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    files.sort();
    let seeds: Vec<Vec<u8>> = files.iter().map(std::fs::read).collect::<Result<_, _>>()?;
    anyhow::ensure!(!seeds.is_empty(), "{}: no seed inputs", dir.display());
    Ok(seeds)
}

/// What a run found.
#[derive(Clone, Debug, Default)]
pub struct Summary {
    /// Inputs executed.
    pub executions: u64,
    /// Inputs that panicked (saved under the crash folder).
    pub crashes: u64,
    /// Inputs slower than the hang limit.
    pub hangs: u64,
    /// Slowest input (s).
    pub slowest_seconds: f64,
    /// Peak resident memory seen (MiB).
    pub peak_rss_mib: f64,
}

/// Resident memory of this process (MiB, Linux).
pub fn rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| s.split_whitespace().nth(1)?.parse::<f64>().ok())
        .map_or(0.0, |pages| pages * 4096.0 / (1024.0 * 1024.0))
}

/// Fuzzes `reader` for `duration` (or `max_executions`), saving panicking inputs in `crashes`.
pub fn fuzz(
    reader: Reader,
    corpus: &Path,
    crashes: &Path,
    seed: u64,
    duration: Duration,
    max_executions: u64,
) -> anyhow::Result<Summary> {
    let seeds = seeds(corpus, reader)?;
    let scratch = Scratch::new(corpus)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut summary = Summary::default();
    let hang = Duration::from_secs(2);
    let start = Instant::now();
    while start.elapsed() < duration && summary.executions < max_executions {
        let input = if summary.executions < seeds.len() as u64 {
            seeds[summary.executions as usize].clone()
        } else {
            let a = &seeds[rng.random_range(0..seeds.len())];
            let b = &seeds[rng.random_range(0..seeds.len())];
            mutate(a, b, &mut rng)
        };
        let t = Instant::now();
        let result =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| scratch.run(reader, &input)));
        let took = t.elapsed();
        summary.executions += 1;
        summary.slowest_seconds = summary.slowest_seconds.max(took.as_secs_f64());
        if took > hang {
            summary.hangs += 1;
            save(crashes, reader, "slow", summary.executions, &input)?;
        }
        match result {
            Ok(r) => r?,
            Err(_) => {
                summary.crashes += 1;
                save(crashes, reader, "panic", summary.executions, &input)?;
            }
        }
        if summary.executions % 256 == 0 {
            summary.peak_rss_mib = summary.peak_rss_mib.max(rss_mib());
        }
    }
    summary.peak_rss_mib = summary.peak_rss_mib.max(rss_mib());
    Ok(summary)
}

fn save(dir: &Path, reader: Reader, what: &str, n: u64, input: &[u8]) -> anyhow::Result<()> {
    let d = dir.join(reader.name());
    std::fs::create_dir_all(&d)?;
    std::fs::write(d.join(format!("{what}-{n:010}")), input)?;
    Ok(())
}

/// Writes the seed corpus: small valid inputs for every reader, plus the fixed companions.
pub fn write_seed_corpus(corpus: &Path) -> anyhow::Result<()> {
    use touchtrack_geometry::Shape;
    let put = |reader: &str, name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        let d = corpus.join(reader);
        std::fs::create_dir_all(&d)?;
        std::fs::write(d.join(name), bytes)?;
        Ok(())
    };
    put(
        "g2o",
        "square.g2o",
        b"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.1 0.1 1.5\nVERTEX_SE2 2 1.0 1.1 3.0\nVERTEX_SE2 3 -0.1 0.9 -1.6\n\
EDGE_SE2 0 1 1 0 1.5707963267948966 100 0 0 100 0 1000\nEDGE_SE2 1 2 1 0 1.5707963267948966 100 0 0 100 0 1000\n\
EDGE_SE2 2 3 1 0 1.5707963267948966 100 0 0 100 0 1000\nEDGE_SE2 3 0 1 0 1.5707963267948966 100 0 0 100 0 1000\n",
    )?;
    put(
        "g2o",
        "chained.g2o",
        b"# no vertices\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0.1 1 0 0 1 0 1\nFIX 0\n",
    )?;
    let tmp = tempfile::tempdir()?;
    let mut c = touchtrack_sim::SequenceConfig::new(Shape::PAPER_RECT, 3);
    c.steps = 70;
    c.render.width = 8;
    c.render.height = 8;
    let seq = touchtrack_sim::simulate_sequence(&c);
    let json = touchtrack_sim::record::write_sequence(tmp.path(), 0, &seq)?;
    put("seq-json", "rect70.json", &std::fs::read(&json)?)?;
    put(
        "png",
        "frame.png",
        &std::fs::read(tmp.path().join("seq/seq_0000/0065.png"))?,
    )?;
    let manifest = touchtrack_data::Manifest::new(
        tmp.path(),
        &[(json.clone(), 70)],
        serde_json::json!({"seed": 3})
            .as_object()
            .cloned()
            .unwrap_or_default(),
    );
    manifest.write(tmp.path())?;
    put(
        "manifest",
        "manifest.json",
        &std::fs::read(tmp.path().join("manifest.json"))?,
    )?;
    let frames: Vec<_> = seq.frames.iter().filter(|f| f.contact).take(5).collect();
    let poses = touchtrack_sim::record::episode_poses(&frames);
    put(
        "paper-json",
        "poses.json",
        serde_json::to_string(&poses)?.as_bytes(),
    )?;
    put(
        "object-json",
        "rectangle.json",
        br#"{"shape": "rectangle", "size_m": [0.2363, 0.1579], "contact_class": "rect-edges", "rate_hz": 30}"#,
    )?;
    let bg = touchtrack_data::MeanStdImage::fit(&[&seq.frames[0].image, &seq.frames[1].image])
        .map_err(anyhow::Error::msg)?;
    let bg_file = tmp.path().join("mean_std_img.json");
    bg.write(&bg_file)?;
    put("mean-std-json", "small.json", &std::fs::read(&bg_file)?)?;
    put(
        "graph-json",
        "flat.json",
        br#"{"params": {"obj_radius": 0.088}, "obj_poses_2d": [[0, 0, 0], [0.01, 0, 0.1]], "ee_poses_2d": [[-0.1, 0, 0], [-0.09, 0, 0.1]], "img_feats": [[0.5, 0.5], [0.52, 0.49]], "contact_flag": [1, [1]], "contact_episode": [0, 0]}"#,
    )?;
    write_push_log_seeds(&put, tmp.path())?;
    let sdf = tmp.path().join("sdf.json");
    touchtrack_geometry::SdfGrid::from_shape(&Shape::PAPER_DISC, 0.02, 0.02)?
        .write_json(&sdf, touchtrack_io::Overwrite::Refuse)?;
    put("sdf-json", "disc.json", &std::fs::read(&sdf)?)?;
    write_model_seeds(corpus, tmp.path())?;
    Ok(())
}

/// Writes one seed: `(reader, file name, bytes)`.
type Put<'a> = dyn Fn(&str, &str, &[u8]) -> anyhow::Result<()> + 'a;

/// Push-log seeds: one simulated push as push-log JSON, MIT Push JSON, MCAP (CDR and ROS 1
/// messages) and a ROS 1 bag.
fn write_push_log_seeds(put: &Put<'_>, tmp: &Path) -> anyhow::Result<()> {
    let mut spec =
        touchtrack_sim::PushSpec::mit_push_like(touchtrack_sim::push::mit_push_block(), 0.00475);
    spec.distance = (0.01, 0.02);
    let push = touchtrack_sim::simulate_push(&spec, 5);
    let mut log = push.log;
    log.object_pose.truncate(40);
    log.tip.truncate(100);
    log.wrench.truncate(100);
    for (format, name) in [
        (touchtrack_data::PushLogFormat::PushLog, "push-log.json"),
        (touchtrack_data::PushLogFormat::MitPush, "mit-push.json"),
    ] {
        let f = tmp.join(name);
        touchtrack_data::write_push_log(&f, &log, format)?;
        put("push-log", name, &std::fs::read(&f)?)?;
    }
    let f = tmp.join("push.mcap");
    touchtrack_ros::pushlog::write_push_log(&f, &log)?;
    put("mcap", "push.mcap", &std::fs::read(&f)?)?;
    let f = tmp.join("push.bag");
    touchtrack_ros::pushlog::write_push_log_bag(&f, &log)?;
    put("ros-bag", "push.bag", &std::fs::read(&f)?)?;
    let f = tmp.join("push-ros1.mcap");
    touchtrack_ros::pushlog::write_push_log_mcap_ros1(&f, &log)?;
    put("mcap", "push-ros1.mcap", &std::fs::read(&f)?)?;
    Ok(())
}

/// Model seeds: configs with and without their checksum, and the fixed weights beside them.
fn write_model_seeds(corpus: &Path, tmp: &Path) -> anyhow::Result<()> {
    use touchtrack_learn::autoencoder::{AutoencoderConfig, KeypointAutoencoder};
    use touchtrack_learn::transform::{FeatureType, TransformConfig, TransformModel, TransformNet};
    let fixed = corpus.join("fixed");
    std::fs::create_dir_all(&fixed)?;
    let mut cfg = TransformConfig::new(
        FeatureType::Keypoint,
        TransformModel::Nonlinear { hidden: vec![4] },
        vec![0.5, 0.5],
        vec![0.1, 0.2],
    );
    cfg.residual_sigma = Some([0.01, 0.01, 0.02]);
    cfg.residual_sigma_by_class = vec![Some([0.01, 0.01, 0.02]), None, None, None];
    TransformNet::new(cfg)?.save(&tmp.join("tf"), touchtrack_io::Overwrite::Refuse)?;
    let ae = AutoencoderConfig {
        input: 8,
        blocks: vec![1],
        width: 2,
        ..AutoencoderConfig::fast()
    };
    KeypointAutoencoder::new(ae)?.save(
        &tmp.join("ae"),
        serde_json::json!({}),
        touchtrack_io::Overwrite::Refuse,
    )?;
    for (reader, dir, fixed_name) in [
        ("transform-config", "tf", "transform"),
        ("autoencoder-config", "ae", "autoencoder"),
    ] {
        let text = std::fs::read_to_string(tmp.join(dir).join("config.json"))?;
        let d = corpus.join(reader);
        std::fs::create_dir_all(&d)?;
        std::fs::write(d.join("with-checksum.json"), &text)?;
        let mut v: serde_json::Value = serde_json::from_str(&text)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("checksum");
        }
        let bare = serde_json::to_string_pretty(&v)?;
        std::fs::write(d.join("without-checksum.json"), &bare)?;
        std::fs::copy(
            tmp.join(dir).join("model.safetensors"),
            fixed.join(format!("{fixed_name}.safetensors")),
        )?;
        if dir == "tf" {
            std::fs::write(fixed.join("transform.json"), &bare)?;
        }
    }
    let d = corpus.join("safetensors");
    std::fs::create_dir_all(&d)?;
    std::fs::copy(
        tmp.join("tf/model.safetensors"),
        d.join("transform.safetensors"),
    )?;
    Ok(())
}
