//! Fuzzing the trainer's readers of outside data: config files, checkpoints, parity cases (both
//! kinds) and conformance recordings, cut, bit-flipped, with hostile values or as random bytes,
//! give `Ok` or `Err` — never a panic or an abort.

mod common;

use dtqn_train::RunConfig;
use dtqn_train::parity::ParityCase;
use dtqn_train::parity_update::UpdateCase;
use proptest::prelude::*;
use std::io::Read;
use std::path::Path;

fn gunzip(path: &Path) -> Vec<u8> {
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap()).read_to_end(&mut out).unwrap();
    out
}

fn mutate(bytes: &[u8], cut: f64, flips: &[(prop::sample::Index, u8)]) -> Vec<u8> {
    let mut b = bytes[..(bytes.len() as f64 * cut) as usize].to_vec();
    for (i, bit) in flips {
        if !b.is_empty() {
            let i = i.index(b.len());
            b[i] ^= 1 << bit;
        }
    }
    b
}

fn flips() -> impl Strategy<Value = Vec<(prop::sample::Index, u8)>> {
    prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 0..4)
}

/// A config's TOML, overlaid and resolved (which builds the environment and bounds the sizes).
fn load_config(text: &str) {
    let base = dtqn_train::preset("demo").unwrap();
    if let Ok(c) = base.overlay_toml(text, "fuzz.toml") {
        let _ = c.resolve();
    }
    if let Ok(c) = RunConfig::from_toml(text, "fuzz.toml") {
        let _ = c.resolve();
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn configs_never_panic(cut in 0.0f64..=1.0, fl in flips()) {
        let text = common::tiny(100).resolve().unwrap().to_toml();
        load_config(&String::from_utf8_lossy(&mutate(text.as_bytes(), cut, &fl)));
    }

    #[test]
    fn checkpoints_never_panic(cut in 0.0f64..=1.0, fl in flips()) {
        let bytes = checkpoint_bytes();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("checkpoint.bin");
        let m = mutate(bytes, cut, &fl);
        std::fs::write(&p, &m).unwrap();
        let r = dtqn_train::checkpoint::load(&p);
        if m != *bytes {
            prop_assert!(r.is_err(), "a damaged checkpoint was accepted");
        }
    }

    #[test]
    fn parity_cases_never_panic(forward in any::<bool>(), cut in 0.0f64..=1.0, fl in flips()) {
        let data = common::manifest_dir().join("tests/data");
        let json = if forward {
            gunzip(&data.join("golden/dqn__car_flag.json.gz"))
        } else {
            gunzip(&data.join("golden-updates/dqn__car_flag.json.gz"))
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("case.json");
        std::fs::write(&p, mutate(&json, cut, &fl)).unwrap();
        let _ = ParityCase::load(&p);
        let _ = UpdateCase::load(&p);
    }

    #[test]
    fn conformance_recordings_never_panic(cut in 0.0f64..=1.0, fl in flips()) {
        let text = gunzip(&common::manifest_dir().join("../dtqn-envs/tests/data/memory_cards_5.jsonl.gz"));
        let m = mutate(&text[..text.len().min(20_000)], cut, &fl);
        let _ = dtqn_envs::conformance::replay_jsonl(&String::from_utf8_lossy(&m));
    }
}

/// Every hostile value in every size or rate field, exhaustively: an error or a valid config,
/// never a panic (an overflow in `resolve` was found this way).
#[test]
fn hostile_config_values_never_panic() {
    let keys = [
        "[train]\nbuffer_capacity",
        "[train]\ncontext_len",
        "[train]\nbatch_size",
        "[train]\nprefill_steps",
        "[train]\ntarget_update_period",
        "[train]\nlr",
        "[train]\ngamma",
        "[train]\nadam_epsilon",
        "[train]\nmax_grad_norm",
        "[network]\nd_model",
        "[network]\nn_heads",
        "[network]\nn_layers",
        "[network]\nobs_embed_per_dim",
        "[network]\ndropout",
        "[eval]\nepisodes",
        "[eval]\nperiod",
        "[eval]\nmax_steps_without_limit",
        "[exploration]\nduration",
        "steps",
        "seed",
    ];
    let values = [
        "0",
        "-1",
        "1e39",
        "nan",
        "inf",
        "9223372036854775807",
        "18446744073709551615",
        "100000000",
        "\"x\"",
        "0.5",
    ];
    for key in keys {
        for value in values {
            load_config(&format!("{key} = {value}\n"));
        }
    }
    // What must be refused is refused.
    for bad in
        ["[train]\nadam_epsilon = 1e39", "[train]\nmax_grad_norm = inf", "[train]\nlr = 1e39"]
    {
        let c = dtqn_train::preset("demo").unwrap().overlay_toml(bad, "x.toml");
        assert!(c.and_then(RunConfig::resolve).is_err(), "{bad} was accepted");
    }
}

/// A real checkpoint of a short run, made once.
fn checkpoint_bytes() -> &'static Vec<u8> {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = common::tiny(50);
        cfg.train.prefill_steps = 40;
        cfg.train.buffer_capacity = 100;
        cfg.eval.period = 25;
        cfg.eval.episodes = 1;
        let opts = dtqn_train::TrainOptions {
            progress: dtqn_train::progress::Progress::Quiet,
            ..Default::default()
        };
        dtqn_train::train(&cfg, dir.path(), &opts).unwrap();
        std::fs::read(dir.path().join("checkpoint.bin")).unwrap()
    })
}
