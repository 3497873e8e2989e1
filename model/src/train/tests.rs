use super::*;
use crate::checkpoint::ModalityNets;
use crate::config::Scale;
use crate::data::WindowStart;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Tensor;
use sensors::corpus::{CorpusConfig, GenerateOptions, generate};

/// A 64 × 64 LiDAR + radar + sonar corpus of `samples` samples.
fn corpus(dir: &Path, samples: u64) {
    let config = CorpusConfig::preset("quick-paired", 3)
        .expect("preset")
        .with_max_samples(samples);
    generate(
        &config,
        dir,
        &GenerateOptions {
            threads: 1,
            shard: None,
        },
        &|_| {},
    )
    .expect("generate");
}

fn tiny(stage: Stage, modality: Option<Modality>, steps: usize) -> TrainConfig {
    TrainConfig {
        batch: 4,
        steps,
        steps_per_epoch: steps.min(10),
        max_samples: None,
        ..TrainConfig::new(stage, modality, Scale::Quick, 5)
    }
}

fn options(data: &Path, out: &Path, from: Option<&Path>) -> TrainOptions {
    TrainOptions {
        data: data.to_path_buf(),
        out: out.to_path_buf(),
        from: from.map(Path::to_path_buf),
        device: Device::flex(),
        progress: false,
    }
}

/// The safetensors bytes of the named parts of a run.
fn bytes_of(model: &Bind, lidar: bool, decoder: bool, radar: bool) -> Vec<u8> {
    let part = Bind {
        lidar: if lidar { model.lidar.clone() } else { None },
        decoder: if decoder { model.decoder.clone() } else { None },
        radar: ModalityNets {
            encoder: if radar {
                model.radar.encoder.clone()
            } else {
                None
            },
            ..ModalityNets::empty()
        },
        ..Bind::empty()
    };
    let mut store = SafetensorsStore::from_bytes(None);
    part.save_into(&mut store).expect("serialise");
    store.get_bytes().expect("bytes")
}

/// The tensors of two safetensors files, by name: `(name, raw bytes)`.
fn tensors(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("header length")) as usize;
    let header: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..8 + n]).expect("header");
    let data = &bytes[8 + n..];
    let mut out: Vec<(String, Vec<u8>)> = header
        .iter()
        .filter(|(k, _)| k.as_str() != "__metadata__")
        .map(|(k, v)| {
            let o = &v["data_offsets"];
            let (a, b) = (
                o[0].as_u64().expect("a") as usize,
                o[1].as_u64().expect("b") as usize,
            );
            (k.clone(), data[a..b].to_vec())
        })
        .collect();
    out.sort();
    out
}

/// Fails naming every tensor whose bytes differ (or that only one side has).
fn assert_same_tensors(a: &[u8], b: &[u8], what: &str) {
    let (a, b) = (tensors(a), tensors(b));
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|(k, _)| k.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "{what}: different tensors");
    let changed: Vec<&str> = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| x.1 != y.1)
        .map(|(x, _)| x.0.as_str())
        .collect();
    assert!(!a.is_empty(), "{what}: no tensors");
    assert!(changed.is_empty(), "{what}: changed {changed:?}");
}

#[test]
fn stages_lower_the_loss_train_what_they_should_and_leave_frozen_parts_bit_identical() {
    let root = tempfile::tempdir().expect("tempdir");
    let data = root.path().join("data");
    corpus(&data, 120);
    let d = Device::flex();

    // Stage 1: a tiny run lowers the reconstruction loss.
    let s1 = root.path().join("s1");
    let report = train(&tiny(Stage::Lidar, None, 40), &options(&data, &s1, None)).expect("s1");
    assert_eq!(report.step, 40);
    let csv = std::fs::read_to_string(s1.join(METRICS_FILE)).expect("metrics");
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 1 + 4, "{csv}");
    let col = rows[0]
        .split(',')
        .position(|c| c == "train_loss")
        .expect("column");
    let loss = |r: &str| {
        r.split(',')
            .nth(col)
            .expect("value")
            .parse::<f64>()
            .expect("f64")
    };
    let (first, last) = (loss(rows[1]), loss(rows[4]));
    assert!(last < 0.9 * first, "loss {first} → {last}");
    let stage1 = checkpoint::load(&s1, &d).expect("load s1");

    // Stage 2: the radar encoder moves, the LiDAR encoder and decoder do not.
    let s2 = root.path().join("s2");
    train(
        &tiny(Stage::Cross, Some(Modality::Radar), 3),
        &options(&data, &s2, Some(&s1)),
    )
    .expect("s2");
    let stage2 = checkpoint::load(&s2, &d).expect("load s2");
    assert_same_tensors(
        &bytes_of(&stage2.model, true, true, false),
        &bytes_of(&stage1.model, true, true, false),
        "frozen LiDAR encoder/decoder in stage 2",
    );
    let fresh = initial_model(
        &tiny(Stage::Cross, Some(Modality::Radar), 3),
        Some(&stage1),
        64,
        &d,
    )
    .expect("initial");
    assert_ne!(
        bytes_of(&stage2.model, false, false, true),
        bytes_of(&fresh, false, false, true),
        "the radar encoder did not train"
    );

    // Stage 3: encoder, LiDAR encoder and decoder stay, though L_T back-propagates
    // through the decoder into the temporal module.
    let s3 = root.path().join("s3");
    train(
        &tiny(Stage::Temporal, Some(Modality::Radar), 3),
        &options(&data, &s3, Some(&s2)),
    )
    .expect("s3");
    let stage3 = checkpoint::load(&s3, &d).expect("load s3");
    assert_same_tensors(
        &bytes_of(&stage3.model, true, true, true),
        &bytes_of(&stage2.model, true, true, true),
        "frozen parts in stage 3",
    );
    assert!(stage3.model.radar.temporal.is_some());
    assert_eq!(stage3.info.step, 3);
    assert!(stage3.info.finished);
}

#[test]
fn a_diverging_run_stops_naming_the_step_and_keeps_the_last_good_checkpoint() {
    let root = tempfile::tempdir().expect("tempdir");
    let data = root.path().join("data");
    corpus(&data, 60);
    let out = root.path().join("run");
    let config = TrainConfig {
        learning_rate: 1e30,
        ..tiny(Stage::Lidar, None, 20)
    };
    let err = train(&config, &options(&data, &out, None)).expect_err("diverges");
    let text = err.to_string();
    assert!(
        matches!(err, TrainError::Diverged { .. }) && text.contains("at step"),
        "{text}"
    );
    // What is on disk is loadable and not the diverged weights.
    let run = checkpoint::load(&out, &Device::flex()).expect("last good checkpoint");
    assert!(!run.info.finished);
    let x = Tensor::<4>::zeros([1, 1, 64, 64], &Device::flex());
    let z = run.model.lidar.as_ref().expect("lidar").forward(x);
    let v = z.into_data().try_to_vec::<f32>().expect("f32");
    assert!(v.iter().all(|x| x.is_finite()));
}

#[test]
fn a_stopped_run_resumes_from_its_checkpoint() {
    let root = tempfile::tempdir().expect("tempdir");
    let data = root.path().join("data");
    corpus(&data, 60);
    let out = root.path().join("run");
    // "Stopped" after 10 of 20 steps: a 10-step run with the 20-step config's checkpoint.
    let full = tiny(Stage::Lidar, None, 20);
    let mut info_config = full.clone();
    info_config.steps = 10;
    train(&info_config, &options(&data, &out, None)).expect("first half");
    let mut info = checkpoint::read_info(&out).expect("info");
    info.config = full.clone();
    info.finished = false;
    std::fs::write(
        out.join(checkpoint::CHECKPOINT_FILE),
        serde_json::to_string(&info).expect("json"),
    )
    .expect("write");
    let report = train(&full, &options(&data, &out, None)).expect("resume");
    assert!(report.resumed);
    assert_eq!((report.steps_run, report.step), (10, 20));
    // A finished run is not retrained; another configuration is refused.
    let again = train(&full, &options(&data, &out, None)).expect("finished");
    assert_eq!(again.steps_run, 0);
    let other = TrainConfig { seed: 99, ..full };
    let err = train(&other, &options(&data, &out, None)).expect_err("other config");
    assert!(err.to_string().contains("another configuration"), "{err}");
}

#[test]
fn a_run_folder_lacking_a_part_its_stage_needs_is_an_error_naming_its_manifest() {
    let root = tempfile::tempdir().expect("tempdir");
    let data = root.path().join("data");
    corpus(&data, 60);
    let out = root.path().join("run");
    let config = tiny(Stage::Lidar, None, 20);
    let mut short = config.clone();
    short.steps = 10;
    train(&short, &options(&data, &out, None)).expect("first half");
    // A hand-edited manifest: the same run, unfinished, without its decoder.
    let mut info = checkpoint::read_info(&out).expect("info");
    info.config = config.clone();
    info.finished = false;
    info.parts.decoder = false;
    let manifest = out.join(checkpoint::CHECKPOINT_FILE);
    std::fs::write(&manifest, serde_json::to_string(&info).expect("json")).expect("write");
    let err = train(&config, &options(&data, &out, None)).expect_err("no decoder");
    let text = err.to_string();
    assert!(
        matches!(err, TrainError::Run { .. })
            && text.contains(&manifest.display().to_string())
            && text.contains("no decoder"),
        "{text}"
    );
    // Stage 3 from a stage-1 run: the run it starts from lacks the radar encoder.
    let s3 = root.path().join("s3");
    info.parts.decoder = true;
    std::fs::write(&manifest, serde_json::to_string(&info).expect("json")).expect("write");
    let err = train(
        &tiny(Stage::Temporal, Some(Modality::Radar), 3),
        &options(&data, &s3, Some(&out)),
    )
    .expect_err("stage 1 run");
    assert!(err.to_string().contains("has no radar"), "{err}");
}

#[test]
fn cached_frozen_latents_give_the_losses_of_encoding_every_step() {
    let root = tempfile::tempdir().expect("tempdir");
    let data = root.path().join("data");
    corpus(&data, 60);
    let device = Device::flex().autodiff();
    device.seed(11);
    let corpus = data::load(
        &data,
        &[Modality::Lidar, Modality::Radar, Modality::Sonar],
        None,
    )
    .expect("load");
    let variants: [(Stage, &[&str]); 4] = [
        (Stage::Cross, &[]),
        (Stage::Cross, &["info-nce-modified"]),
        (Stage::Temporal, &[]),
        (Stage::Temporal, &["windowing"]),
    ];
    for (stage, variant) in variants {
        let mut config = tiny(stage, Some(Modality::Radar), 1);
        for v in variant {
            config.apply_variant(v).expect("variant");
        }
        let (trainable, frozen) = split(&config, fresh_model(&config, 64, &device));
        let nets = StageNets::of(&config, &trainable, &frozen).expect("nets");
        let cached = FrozenLatents::new(&nets, &corpus, &device);
        let none = FrozenLatents::none();
        let pool = corpus.windows(None, config.window_frames());
        let starts = [pool[0], pool[pool.len() / 2], pool[pool.len() - 1]];
        let loss_of = |frozen: &FrozenLatents| {
            let part = part_loss(&config, &nets, frozen, &corpus, &starts, &device);
            combine(&config, vec![part], &device)
        };
        let (with, without) = (loss_of(&cached), loss_of(&none));
        for ((name, a), (_, b)) in with.terms.iter().zip(&without.terms) {
            let (a, b) = (scalar(a), scalar(b));
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                "{stage:?} {variant:?} {name}: cached {a} vs per step {b}"
            );
        }
        assert!(cached.holds_any(), "{stage:?} {variant:?}: nothing cached");
    }
}

/// Every float parameter's gradient, in visiting order.
struct GradValues<'a> {
    grads: &'a burn::optim::GradientsParams,
    out: Vec<Vec<f32>>,
}

impl burn::module::ModuleVisitor for GradValues<'_> {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.out
                .push(g.into_data().try_to_vec::<f32>().expect("f32 gradient"));
        }
    }
}

#[test]
fn a_batch_in_parts_on_worker_threads_gives_the_whole_batchs_loss_and_gradients() {
    let root = tempfile::tempdir().expect("tempdir");
    let data = root.path().join("data");
    corpus(&data, 60);
    let device = Device::flex().autodiff();
    device.seed(3);
    let corpus = data::load(
        &data,
        &[Modality::Lidar, Modality::Radar, Modality::Sonar],
        None,
    )
    .expect("load");
    let cases: [(Stage, Option<Modality>, &[&str]); 5] = [
        (Stage::Lidar, None, &[]),
        (Stage::Cross, Some(Modality::Radar), &[]),
        (Stage::Cross, Some(Modality::Sonar), &["latent-combined"]),
        (Stage::Temporal, Some(Modality::Radar), &[]),
        (Stage::Baseline, Some(Modality::Radar), &[]),
    ];
    for (stage, modality, variant) in cases {
        let mut whole = TrainConfig {
            batch: 6,
            batch_parts: 1,
            ..tiny(stage, modality, 1)
        };
        for v in variant {
            whole.apply_variant(v).expect("variant");
        }
        let (trainable, frozen) = split(&whole, fresh_model(&whole, 64, &device));
        let nets = StageNets::of(&whole, &trainable, &frozen).expect("nets");
        let latents = FrozenLatents::new(&nets, &corpus, &device);
        let pool = corpus.windows(None, whole.window_frames());
        let starts: Vec<WindowStart> = (0..6).map(|k| pool[k * pool.len() / 6]).collect();
        let outcome = |parts: usize| {
            let config = TrainConfig {
                batch_parts: parts,
                ..whole.clone()
            };
            let stepper = Stepper::new(&config, &frozen, &latents, &corpus, &device);
            let outcome = stepper.step(&trainable, &starts).expect("step");
            let mut visitor = GradValues {
                grads: &outcome.grads,
                out: Vec::new(),
            };
            trainable.visit(&mut visitor);
            (outcome.terms, outcome.total, visitor.out)
        };
        let (terms_1, total_1, grads_1) = outcome(1);
        let (terms_3, total_3, grads_3) = outcome(3);
        let what = format!("{stage:?} {variant:?}");
        assert!(
            (total_1 - total_3).abs() < 1e-5 * total_1.abs().max(1.0),
            "{what}: total {total_1} vs {total_3}"
        );
        assert_eq!(terms_1.len(), terms_3.len(), "{what}");
        for ((name, a), (_, b)) in terms_1.iter().zip(&terms_3) {
            assert!(
                (a - b).abs() < 1e-5 * a.abs().max(1.0),
                "{what} {name}: {a} vs {b}"
            );
        }
        assert!(!grads_1.is_empty(), "{what}: no gradients");
        assert_eq!(
            grads_1.len(),
            grads_3.len(),
            "{what}: gradients of other parameters"
        );
        let scale = grads_1
            .iter()
            .flatten()
            .fold(0f32, |m, g| m.max(g.abs()))
            .max(1e-12);
        for (a, b) in grads_1.iter().zip(&grads_3) {
            for (x, y) in a.iter().zip(b) {
                assert!(
                    (x - y).abs() <= 1e-4 * scale,
                    "{what}: gradient {x} vs {y} (largest {scale})"
                );
            }
        }
    }
}

#[test]
fn the_same_seed_trains_the_same_way() {
    let root = tempfile::tempdir().expect("tempdir");
    let data = root.path().join("data");
    corpus(&data, 60);
    let s1 = root.path().join("s1");
    train(&tiny(Stage::Lidar, None, 4), &options(&data, &s1, None)).expect("s1");
    let losses = |out: &Path| {
        train(
            &tiny(Stage::Cross, Some(Modality::Radar), 20),
            &options(&data, out, Some(&s1)),
        )
        .expect("s2");
        let csv = std::fs::read_to_string(out.join(METRICS_FILE)).expect("metrics");
        let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
        csv.lines()
            .skip(1)
            .map(|row| {
                header
                    .iter()
                    .zip(row.split(','))
                    .filter(|(h, _)| **h != "samples_per_s")
                    .map(|(_, v)| v.to_string())
                    .collect::<Vec<_>>()
            })
            .collect::<Vec<_>>()
    };
    let (a, b) = (
        losses(&root.path().join("a")),
        losses(&root.path().join("b")),
    );
    assert_eq!(a.len(), 2, "two epochs of 10 steps");
    assert_eq!(a, b, "the same seed, another loss");
}
