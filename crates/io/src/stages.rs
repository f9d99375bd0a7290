//! A pipeline of typed, content-addressed stages: what `reproduce` and `demo` are made of,
//! usable by any program that links the libraries.
//!
//! A [`Stage`] is a value: a name, serialisable parameters, the files it reads and the paths
//! it writes, and the work itself. Its key is a SHA-256 of the program's version, the
//! stage's name, its parameters in canonical JSON (object keys sorted, so field order does
//! not matter), a context shared by every stage (the configuration text) and the bytes of
//! each input file. A stage whose key equals the one recorded after its last successful run,
//! and whose outputs all exist, is skipped; otherwise its outputs are removed and it runs
//! again. Inputs are declared, and every input must lie under an output of an earlier stage
//! or already exist when the stage is added, so the list is a dependency graph: a changed
//! parameter reruns its stage and, through the changed output bytes, exactly the stages that
//! read what it wrote; a changed version reruns everything; an interrupted run resumes at
//! the first unfinished stage.

use crate::atomic::write_atomic;
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One step of a [`Pipeline`] (added with [`Pipeline::add`]).
struct Stage<'a, E> {
    /// Unique name; the marker `stages/<name>.json` under the pipeline's directory.
    pub name: String,
    /// The stage's parameters, canonical JSON.
    pub params: String,
    /// Files whose bytes the stage reads.
    pub inputs: Vec<PathBuf>,
    /// Files or directories the stage writes (removed before it reruns).
    pub outputs: Vec<PathBuf>,
    run: Box<dyn FnOnce() -> Result<(), E> + 'a>,
}

/// How one stage went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageRecord {
    /// The stage's name.
    pub name: String,
    /// Seconds its last real run took (the recorded figure when it was cached now).
    pub seconds: f64,
    /// Skipped because its key and outputs were there.
    pub cached: bool,
    /// Its key (hex SHA-256).
    pub key: String,
}

/// What a pipeline tells its observer as it goes.
#[derive(Debug, Clone, Copy)]
pub struct StageEvent<'s> {
    /// Position in the list, from 1.
    pub index: usize,
    /// Number of stages.
    pub total: usize,
    /// The stage's name.
    pub name: &'s str,
    /// The stage is skipped.
    pub cached: bool,
}

/// Why a pipeline stopped.
#[derive(Debug)]
pub enum PipelineError<E> {
    /// Building the list: a stage name used twice.
    Duplicate(String),
    /// Building the list: an input that no earlier stage writes and that does not exist.
    Undeclared {
        /// The stage.
        stage: String,
        /// The input.
        input: PathBuf,
    },
    /// Parameters that do not serialise to JSON.
    Params {
        /// The stage.
        stage: String,
        /// What serde said.
        msg: String,
    },
    /// Reading an input or writing a marker.
    Io {
        /// The stage.
        stage: String,
        /// The file system's error, with the path.
        err: crate::Error,
    },
    /// The stage's own work failed (its marker is not written, so it reruns next time).
    Stage {
        /// The stage.
        stage: String,
        /// Its error.
        err: E,
    },
}

impl<E: fmt::Display> fmt::Display for PipelineError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PipelineError::Duplicate(n) => write!(f, "stage {n} is listed twice"),
            PipelineError::Undeclared { stage, input } => write!(
                f,
                "stage {stage}: input {} is written by no earlier stage and does not exist",
                input.display()
            ),
            PipelineError::Params { stage, msg } => {
                write!(f, "stage {stage}: parameters do not serialise: {msg}")
            }
            PipelineError::Io { stage, err } => write!(f, "stage {stage}: {err}"),
            PipelineError::Stage { stage, err } => write!(f, "stage {stage}: {err}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> std::error::Error for PipelineError<E> {}

/// An ordered list of stages over one output directory.
pub struct Pipeline<'a, E> {
    dir: PathBuf,
    version: String,
    context: String,
    stages: Vec<Stage<'a, E>>,
}

/// `value` as JSON with every object's keys in sorted order (independent of field order and
/// of serde_json's map type).
fn canonical(value: &serde_json::Value) -> String {
    fn write(v: &serde_json::Value, out: &mut String) {
        match v {
            serde_json::Value::Object(m) => {
                let mut keys: Vec<&String> = m.keys().collect();
                keys.sort();
                out.push('{');
                for (i, k) in keys.into_iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    out.push_str(&serde_json::Value::String(k.clone()).to_string());
                    out.push(':');
                    write(&m[k], out);
                }
                out.push('}');
            }
            serde_json::Value::Array(a) => {
                out.push('[');
                for (i, x) in a.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    write(x, out);
                }
                out.push(']');
            }
            other => out.push_str(&other.to_string()),
        }
    }
    let mut s = String::new();
    write(value, &mut s);
    s
}

/// Feeds one length-prefixed field to the hash, so that no two field lists collide by
/// concatenation.
fn field(h: &mut Sha256, bytes: &[u8]) {
    h.update((bytes.len() as u64).to_le_bytes());
    h.update(bytes);
}

impl<'a, E> Pipeline<'a, E> {
    /// An empty pipeline writing its markers under `dir/stages`. `version` identifies the
    /// program (a change reruns every stage); `context` is hashed into every key (e.g. the
    /// configuration text every stage may read).
    pub fn new(dir: &Path, version: &str, context: &str) -> Self {
        Pipeline {
            dir: dir.to_path_buf(),
            version: version.to_string(),
            context: context.to_string(),
            stages: Vec::new(),
        }
    }

    /// Appends a stage whose work `run` gets its parameters (their canonical JSON is part of
    /// the key). Refuses a name used before and an input that is neither under an earlier
    /// stage's output nor an existing file.
    pub fn add<T: Serialize + 'a>(
        &mut self,
        name: &str,
        params: T,
        inputs: &[PathBuf],
        outputs: &[PathBuf],
        run: impl FnOnce(T) -> Result<(), E> + 'a,
    ) -> Result<(), PipelineError<E>> {
        if self.stages.iter().any(|s| s.name == name) {
            return Err(PipelineError::Duplicate(name.to_string()));
        }
        for i in inputs {
            if self.producer(i).is_none() && !i.exists() {
                return Err(PipelineError::Undeclared {
                    stage: name.to_string(),
                    input: i.clone(),
                });
            }
        }
        let value = serde_json::to_value(&params).map_err(|e| PipelineError::Params {
            stage: name.to_string(),
            msg: e.to_string(),
        })?;
        self.stages.push(Stage {
            name: name.to_string(),
            params: canonical(&value),
            inputs: inputs.to_vec(),
            outputs: outputs.to_vec(),
            run: Box::new(move || run(params)),
        });
        Ok(())
    }

    /// Number of stages.
    pub fn len(&self) -> usize {
        self.stages.len()
    }

    /// No stages.
    pub fn is_empty(&self) -> bool {
        self.stages.is_empty()
    }

    /// The stages' names, in order.
    pub fn names(&self) -> Vec<&str> {
        self.stages.iter().map(|s| s.name.as_str()).collect()
    }

    /// Index of the last stage so far whose outputs hold `path`.
    fn producer(&self, path: &Path) -> Option<usize> {
        self.stages
            .iter()
            .rposition(|s| s.outputs.iter().any(|o| path.starts_with(o)))
    }

    /// The stages that read, directly or through others, what stage `name` writes (in order;
    /// empty for an unknown name).
    pub fn downstream_of(&self, name: &str) -> Vec<&str> {
        let Some(start) = self.stages.iter().position(|s| s.name == name) else {
            return Vec::new();
        };
        let mut reached = vec![false; self.stages.len()];
        reached[start] = true;
        for (j, s) in self.stages.iter().enumerate().skip(start + 1) {
            reached[j] = s.inputs.iter().any(|i| {
                self.stages[..j]
                    .iter()
                    .enumerate()
                    .any(|(k, p)| reached[k] && p.outputs.iter().any(|o| i.starts_with(o)))
            });
        }
        self.stages
            .iter()
            .zip(&reached)
            .skip(start + 1)
            .filter(|(_, r)| **r)
            .map(|(s, _)| s.name.as_str())
            .collect()
    }

    /// Runs every stage in order (or skips it), telling `observe` before each; stops at the
    /// first failure, leaving the stages before it recorded.
    pub fn run(
        self,
        mut observe: impl FnMut(StageEvent<'_>),
    ) -> Result<Vec<StageRecord>, PipelineError<E>> {
        let total = self.stages.len();
        let mut records = Vec::with_capacity(total);
        for (index, s) in self.stages.into_iter().enumerate() {
            // Each key is computed just before its stage: its inputs are earlier outputs.
            let key = stage_key(&self.version, &self.context, &s)?;
            let marker = self.dir.join("stages").join(format!("{}.json", s.name));
            let recorded = std::fs::read_to_string(&marker)
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
            let cached = recorded.as_ref().is_some_and(|v| v["key"] == key.as_str())
                && s.outputs.iter().all(|o| o.exists());
            observe(StageEvent {
                index: index + 1,
                total,
                name: &s.name,
                cached,
            });
            let seconds = if cached {
                recorded
                    .as_ref()
                    .and_then(|v| v["seconds"].as_f64())
                    .unwrap_or(0.0)
            } else {
                for o in &s.outputs {
                    if o.is_dir() {
                        let _ = std::fs::remove_dir_all(o);
                    } else if o.exists() {
                        let _ = std::fs::remove_file(o);
                    }
                }
                let start = Instant::now();
                (s.run)().map_err(|err| PipelineError::Stage {
                    stage: s.name.clone(),
                    err,
                })?;
                let seconds = start.elapsed().as_secs_f64();
                let text = serde_json::json!({
                    "key": key,
                    "seconds": seconds,
                    "version": self.version,
                })
                .to_string();
                write_atomic(&marker, text.as_bytes()).map_err(|err| PipelineError::Io {
                    stage: s.name.clone(),
                    err,
                })?;
                seconds
            };
            records.push(StageRecord {
                name: s.name,
                seconds,
                cached,
                key,
            });
        }
        Ok(records)
    }
}

/// SHA-256 of the version, the stage's name and canonical parameters, the context and its
/// input files' bytes, as hex.
fn stage_key<E>(
    version: &str,
    context: &str,
    s: &Stage<'_, E>,
) -> Result<String, PipelineError<E>> {
    let mut h = Sha256::new();
    field(&mut h, b"dyna-lflh stage key 1");
    field(&mut h, version.as_bytes());
    field(&mut h, s.name.as_bytes());
    field(&mut h, s.params.as_bytes());
    field(&mut h, context.as_bytes());
    for i in &s.inputs {
        let bytes = std::fs::read(i).map_err(|e| PipelineError::Io {
            stage: s.name.clone(),
            err: crate::Error::io(i, e),
        })?;
        field(&mut h, &bytes);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    /// A toy pipeline: `a` writes a.txt from its parameter, `b` reads a.txt and writes
    /// b.txt, `c` reads b.txt, `d` writes d.txt from nothing. Returns the names that ran.
    fn toy(dir: &Path, version: &str, a_param: u32, d_param: u32) -> Vec<String> {
        let ran = RefCell::new(Vec::new());
        let (a, b, c, d) = (
            dir.join("a.txt"),
            dir.join("b.txt"),
            dir.join("c/out.txt"),
            dir.join("d.txt"),
        );
        let mut p = Pipeline::<String>::new(dir, version, "config text");
        p.add("a", a_param, &[], std::slice::from_ref(&a), |_| {
            ran.borrow_mut().push("a".to_string());
            std::fs::write(&a, format!("a{a_param}")).map_err(|e| e.to_string())
        })
        .unwrap();
        p.add(
            "b",
            ("double", 2),
            std::slice::from_ref(&a),
            std::slice::from_ref(&b),
            |_| {
                ran.borrow_mut().push("b".to_string());
                let t = std::fs::read_to_string(&a).map_err(|e| e.to_string())?;
                std::fs::write(&b, format!("{t}{t}")).map_err(|e| e.to_string())
            },
        )
        .unwrap();
        p.add(
            "c",
            serde_json::json!({"x": 1, "y": [1, 2]}),
            std::slice::from_ref(&b),
            &[dir.join("c")],
            |_| {
                ran.borrow_mut().push("c".to_string());
                std::fs::create_dir_all(dir.join("c")).map_err(|e| e.to_string())?;
                std::fs::write(&c, "c").map_err(|e| e.to_string())
            },
        )
        .unwrap();
        p.add("d", d_param, &[], std::slice::from_ref(&d), |_| {
            ran.borrow_mut().push("d".to_string());
            std::fs::write(&d, format!("d{d_param}")).map_err(|e| e.to_string())
        })
        .unwrap();
        assert_eq!(p.downstream_of("a"), vec!["b", "c"]);
        assert_eq!(p.downstream_of("b"), vec!["c"]);
        assert!(p.downstream_of("d").is_empty());
        let records = p.run(|_| {}).unwrap();
        assert_eq!(records.len(), 4);
        ran.into_inner()
    }

    #[test]
    fn a_changed_setting_reruns_exactly_its_downstream_and_a_new_version_everything() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path();
        assert_eq!(toy(dir, "v1", 1, 1), ["a", "b", "c", "d"]);
        // Nothing changed: nothing runs.
        assert!(toy(dir, "v1", 1, 1).is_empty());
        // a's parameter: a and what reads it (b, and c through b); d stays.
        assert_eq!(toy(dir, "v1", 2, 1), ["a", "b", "c"]);
        // d's parameter: d alone.
        assert_eq!(toy(dir, "v1", 2, 5), ["d"]);
        // A new program version: everything.
        assert_eq!(toy(dir, "v2", 2, 5), ["a", "b", "c", "d"]);
        // A missing output: that stage; its output's bytes are the same, so nothing after it.
        std::fs::remove_file(dir.join("b.txt")).unwrap();
        assert_eq!(toy(dir, "v2", 2, 5), ["b"]);
        // An output changed by hand: the stages reading it rerun.
        std::fs::write(dir.join("a.txt"), "tampered").unwrap();
        assert_eq!(toy(dir, "v2", 2, 5), ["b", "c"]);
    }

    #[test]
    fn a_failed_stage_records_nothing_and_the_rerun_resumes_there() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path();
        let out = dir.join("one.txt");
        let build = |fail: bool, ran: &RefCell<Vec<&'static str>>| {
            let mut p = Pipeline::<String>::new(dir, "v", "");
            let o = out.clone();
            p.add("one", 0, &[], std::slice::from_ref(&out), move |_| {
                ran.borrow_mut().push("one");
                std::fs::write(&o, "1").map_err(|e| e.to_string())
            })
            .unwrap();
            p.add("two", 0, std::slice::from_ref(&out), &[], move |_| {
                ran.borrow_mut().push("two");
                if fail {
                    Err("out of luck".to_string())
                } else {
                    Ok(())
                }
            })
            .unwrap();
            p.run(|_| {})
        };
        let ran = RefCell::new(Vec::new());
        let e = build(true, &ran).unwrap_err().to_string();
        assert_eq!(e, "stage two: out of luck");
        assert!(!dir.join("stages/two.json").exists());
        assert_eq!(*ran.borrow(), ["one", "two"]);
        let ran = RefCell::new(Vec::new());
        let records = build(false, &ran).unwrap();
        assert_eq!(*ran.borrow(), ["two"]);
        assert!(records[0].cached && !records[1].cached);
        assert_eq!(records[0].key.len(), 64);
    }

    #[test]
    fn keys_ignore_field_order_but_not_values_context_or_input_bytes() {
        let t = tempfile::tempdir().unwrap();
        let dir = t.path();
        let input = dir.join("in.txt");
        std::fs::write(&input, "x").unwrap();
        let key = |params: serde_json::Value, context: &str| {
            let mut p = Pipeline::<String>::new(dir, "v", context);
            p.add("s", params, std::slice::from_ref(&input), &[], |_| Ok(()))
                .unwrap();
            stage_key(&p.version, &p.context, &p.stages[0]).unwrap()
        };
        let a = key(serde_json::json!({"seed": 1, "epochs": 4}), "c");
        // serde_json's map would sort these already; the canonical form sorts regardless.
        let mut m = serde_json::Map::new();
        m.insert("epochs".into(), 4.into());
        m.insert("seed".into(), 1.into());
        assert_eq!(
            canonical(&serde_json::Value::Object(m)),
            r#"{"epochs":4,"seed":1}"#
        );
        assert_eq!(a, key(serde_json::json!({"epochs": 4, "seed": 1}), "c"));
        assert_ne!(a, key(serde_json::json!({"seed": 2, "epochs": 4}), "c"));
        assert_ne!(a, key(serde_json::json!({"seed": 1, "epochs": 4}), "other"));
        std::fs::write(&input, "y").unwrap();
        assert_ne!(a, key(serde_json::json!({"seed": 1, "epochs": 4}), "c"));
        // SHA-256 itself, against the standard's test vector ("abc").
        let d: String = Sha256::digest(b"abc")
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(
            d,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn undeclared_inputs_and_duplicate_names_are_refused() {
        let t = tempfile::tempdir().unwrap();
        let mut p = Pipeline::<String>::new(t.path(), "v", "");
        let ghost = t.path().join("nobody/writes.this");
        let e = p
            .add("s", 0, std::slice::from_ref(&ghost), &[], |_| Ok(()))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("stage s") && e.contains("nobody/writes.this"),
            "{e}"
        );
        // Under an earlier stage's output directory is declared.
        p.add("w", 0, &[], &[t.path().join("nobody")], |_| Ok(()))
            .unwrap();
        p.add("s", 0, std::slice::from_ref(&ghost), &[], |_| Ok(()))
            .unwrap();
        let e = p.add("w", 1, &[], &[], |_| Ok(())).unwrap_err().to_string();
        assert_eq!(e, "stage w is listed twice");
        assert_eq!(p.names(), ["w", "s"]);
    }
}
