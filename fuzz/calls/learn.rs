//! What the `config`, `decoder_json`, `obstacle_sets` and `model_dir` fuzz targets do with an
//! input, shared by the targets and by the normal test suite's replay of the kept inputs
//! (`crates/config/tests/fuzz_inputs.rs`).

use lflh_config::Config;
use lflh_learn::Device;
use lflh_learn::halluc::train::Trainer;
use lflh_learn::planner::train::PlannerTrainer;
use std::path::Path;

/// Parses a config file; a config that parses must also survive its own `config show`
/// (written as TOML and read back, it is the same config). True when it parsed.
pub fn config(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let Ok(cfg) = Config::parse(text) else {
        return false;
    };
    let back = Config::parse(&cfg.to_toml()).expect("a valid config's TOML parses");
    assert_eq!(back, cfg, "a config changed through its own TOML");
    true
}

/// Solves a decoder problem file (`hallucinate decode`); every problem gives a solution or an
/// error. True when the file was accepted.
pub fn decoder_json(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    match lflh_learn::decode_file::solve_file(text) {
        Ok(solutions) => {
            assert!(solutions.iter().all(|s| s.is_object()));
            true
        }
        Err(_) => false,
    }
}

/// Parses an obstacle-set file (`hallucinate sample`'s output, `planner train --samples`);
/// true when it loaded.
pub fn obstacle_sets(data: &[u8]) -> bool {
    std::str::from_utf8(data)
        .is_ok_and(|t| lflh_learn::halluc::sets::parse_sets_csv(t, Path::new("fuzz.csv")).is_ok())
}

/// Separates the files of a model directory in a `model_dir` input.
pub const FILE_SEPARATOR: &[u8] = b"\n--8<-- next file --8<--\n";

/// The files of a checkpoint directory, in the order a `model_dir` input holds them.
pub const MODEL_FILES: [&str; 3] = ["state.json", "model.bpk", "optimizer.bpk"];

/// Writes the input as a checkpoint directory in `dir` and loads it: the first byte picks a
/// planner (even) or a hallucination model (odd) checkpoint, the rest is `state.json`,
/// `model.bpk` and `optimizer.bpk` separated by [`FILE_SEPARATOR`] (a missing part: a missing
/// file). A planner that loads is also built into its deployed form and run once. True when it
/// loaded.
pub fn model_dir(data: &[u8], dir: &Path) -> bool {
    let Some((&kind, rest)) = data.split_first() else {
        return false;
    };
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).expect("make the directory");
    for (name, part) in MODEL_FILES.iter().zip(split(rest, FILE_SEPARATOR)) {
        std::fs::write(dir.join(name), part).expect("write a file");
    }
    if kind % 2 == 0 {
        let Ok(t) = PlannerTrainer::load(dir, Device::default()) else {
            return false;
        };
        let net = t.net.fast();
        let spec = t.net_spec();
        let scans = vec![vec![1.0f32; spec.beams]; spec.history];
        let refs: Vec<&[f32]> = scans.iter().map(|s| s.as_slice()).collect();
        let goal = vec![0.5f32; net.context()];
        assert!(!net.outputs(&refs, &goal).is_empty());
        true
    } else {
        Trainer::load(dir, Device::default()).is_ok()
    }
}

/// `data` cut at every `sep`.
fn split<'a>(data: &'a [u8], sep: &[u8]) -> Vec<&'a [u8]> {
    let mut parts = Vec::new();
    let mut rest = data;
    while let Some(i) = rest.windows(sep.len()).position(|w| w == sep) {
        parts.push(&rest[..i]);
        rest = &rest[i + sep.len()..];
    }
    parts.push(rest);
    parts
}
