//! Atomic checkpoint directories: everything is written into a fresh sibling directory,
//! which then replaces the old checkpoint, so a crash never leaves a half-written one.

use std::path::{Path, PathBuf};

/// A checkpoint problem: the file or directory, and what went wrong.
#[derive(Debug, thiserror::Error)]
#[error("checkpoint {path}: {message}")]
pub struct CheckpointError {
    /// File or directory.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

impl CheckpointError {
    /// The problem `message` with `path`.
    pub fn new(path: &Path, message: impl Into<String>) -> Self {
        CheckpointError {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Writes `dir` through `fill` (which gets the temporary directory). On error, the previous
/// checkpoint, if any, is untouched.
pub fn write_dir(
    dir: &Path,
    fill: impl FnOnce(&Path) -> Result<(), CheckpointError>,
) -> Result<(), CheckpointError> {
    let io = |p: &Path, e: std::io::Error| CheckpointError::new(p, e.to_string());
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| io(parent, e))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| io(&tmp, e))?;
    if let Err(e) = fill(&tmp) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    // Swap: the old checkpoint is removed only after the new one is in place.
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| io(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| io(dir, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// Rewrites a safetensors file in a canonical form: the header's keys (tensors and the
/// `__metadata__` entries) sorted, compact JSON padded with spaces to a multiple of 8
/// bytes, the tensor data unchanged, as a new file with the process's default mode. The
/// writer keeps its metadata in a hash map (a different order on every run) and creates the
/// file private to its owner; after this, two identical runs write identical bytes.
pub fn canonical_safetensors(path: &Path) -> Result<(), CheckpointError> {
    use std::collections::BTreeMap;
    let io = |e: std::io::Error| CheckpointError::new(path, e.to_string());
    let bytes = std::fs::read(path).map_err(io)?;
    let bad = |m: &str| CheckpointError::new(path, format!("not a safetensors file ({m})"));
    let n = bytes
        .get(..8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize)
        .ok_or_else(|| bad("shorter than its header length"))?;
    let end = 8usize
        .checked_add(n)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad("header longer than the file"))?;
    let header: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&bytes[8..end]).map_err(|e| bad(&e.to_string()))?;
    let header: BTreeMap<String, serde_json::Value> = header
        .into_iter()
        .map(|(k, v)| {
            let v = match v {
                serde_json::Value::Object(m) if k == "__metadata__" => {
                    let sorted: BTreeMap<String, serde_json::Value> = m.into_iter().collect();
                    serde_json::to_value(sorted).expect("a map serialises")
                }
                v => v,
            };
            (k, v)
        })
        .collect();
    let mut text = serde_json::to_string(&header).expect("a map serialises");
    while !text.len().is_multiple_of(8) {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - end);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(&bytes[end..]);
    // A new file (not the writer's, with its mode) in the checkpoint's temporary directory.
    std::fs::remove_file(path).map_err(io)?;
    std::fs::write(path, out).map_err(io)
}

/// Gives a module's parameters the ids 1, 2, 3, … in traversal order.
///
/// burn draws each parameter's id at random when the module is built, and both the burnpack
/// weights and the optimiser state (keyed by id) store them, so two identical runs would write
/// files that differ in those bytes. With ids fixed by position, the same seed and data give
/// byte-identical checkpoints; a loaded checkpoint keeps the ids it was saved with, which are
/// these.
pub fn sequential_param_ids<M: burn::module::Module>(module: M) -> M {
    use burn::module::{ModuleMapper, Param, ParamId};
    use burn::tensor::{Bool, Int, Tensor};
    struct Sequential(u64);
    impl Sequential {
        fn next(&mut self) -> ParamId {
            self.0 += 1;
            ParamId::from(self.0)
        }
    }
    impl ModuleMapper for Sequential {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let (_, value, mapper) = p.consume();
            Param::from_mapped_value(self.next(), value, mapper)
        }
        fn map_int<const D: usize>(&mut self, p: Param<Tensor<D, Int>>) -> Param<Tensor<D, Int>> {
            let (_, value, mapper) = p.consume();
            Param::from_mapped_value(self.next(), value, mapper)
        }
        fn map_bool<const D: usize>(
            &mut self,
            p: Param<Tensor<D, Bool>>,
        ) -> Param<Tensor<D, Bool>> {
            let (_, value, mapper) = p.consume();
            Param::from_mapped_value(self.next(), value, mapper)
        }
    }
    module.map(&mut Sequential(0))
}

/// Writes an optimiser's state to `path` as burnpack with its tensors in name order.
///
/// burn collects the per-parameter state from a hash map, so the order of the tensors in
/// `ModuleOptimizer::save`'s file changes from run to run; reading it back does not depend on
/// the order, so a sorted file loads the same and two identical runs write the same bytes.
pub fn save_optimizer(
    optim: &burn::optim::ModuleOptimizer,
    path: &Path,
) -> Result<(), CheckpointError> {
    let err = |e: &dyn std::fmt::Debug| CheckpointError::new(path, format!("{e:?}"));
    let bytes = optim.into_bytes().map_err(|e| err(&e))?;
    let reader = burn_pack::Reader::from_bytes(bytes).map_err(|e| err(&e))?;
    let scalars = reader.scalars().clone();
    let metadata = reader.metadata().clone();
    let mut tensors = reader.into_tensors().map_err(|e| err(&e))?;
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    let mut writer = burn_pack::Writer::new(tensors);
    for (key, value) in &scalars {
        writer = writer.with_scalar(key, *value);
    }
    for (key, value) in &metadata {
        writer = writer.with_metadata(key, value);
    }
    let out = writer.into_bytes().map_err(|e| err(&e))?;
    std::fs::write(path, &out[..]).map_err(|e| CheckpointError::new(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(header: &str, data: &[u8]) -> Vec<u8> {
        let mut v = (header.len() as u64).to_le_bytes().to_vec();
        v.extend_from_slice(header.as_bytes());
        v.extend_from_slice(data);
        v
    }

    #[test]
    fn floats_in_checkpoint_json_read_back_bit_identical() {
        // state.json and episodes.jsonl go through serde_json: its exact float parsing
        // (`float_roundtrip`) makes a resumed run read back the very numbers it wrote.
        let mut rng = lflh_core::rng::rng_for(3, &[]);
        for _ in 0..20_000 {
            let x = f64::from_bits(rand::RngExt::random::<u64>(&mut rng));
            if !x.is_finite() {
                continue;
            }
            let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{x:e}");
        }
    }

    #[test]
    fn safetensors_headers_become_one_canonical_form() {
        let d = std::env::temp_dir().join(format!("lflh-st-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let data = [1u8, 2, 3, 4, 5, 6, 7, 8];
        let t = r#""w":{"dtype":"U8","shape":[8],"data_offsets":[0,8]}"#;
        let a = format!(r#"{{"__metadata__":{{"format":"pt","producer":"x"}},{t}}}"#);
        let b = format!(r#"{{{t},"__metadata__":{{"producer":"x","format":"pt"}}}}  "#);
        let (pa, pb) = (d.join("a.safetensors"), d.join("b.safetensors"));
        std::fs::write(&pa, file(&a, &data)).unwrap();
        std::fs::write(&pb, file(&b, &data)).unwrap();
        assert_ne!(std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
        canonical_safetensors(&pa).unwrap();
        canonical_safetensors(&pb).unwrap();
        let (ca, cb) = (std::fs::read(&pa).unwrap(), std::fs::read(&pb).unwrap());
        assert_eq!(ca, cb);
        // Still a safetensors file: the length prefix, a JSON header on an 8-byte boundary,
        // the same tensor bytes after it.
        let n = u64::from_le_bytes(ca[..8].try_into().unwrap()) as usize;
        assert_eq!(n % 8, 0);
        let h: serde_json::Value = serde_json::from_slice(&ca[8..8 + n]).unwrap();
        assert_eq!(h["w"]["data_offsets"], serde_json::json!([0, 8]));
        assert_eq!(h["__metadata__"]["producer"], "x");
        assert_eq!(&ca[8 + n..], &data);
        std::fs::write(d.join("bad.safetensors"), [0xff; 12]).unwrap();
        let e = canonical_safetensors(&d.join("bad.safetensors")).unwrap_err();
        assert!(e.to_string().contains("not a safetensors file"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
