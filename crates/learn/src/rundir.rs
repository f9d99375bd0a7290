//! A training run's directory: whether a run starts or resumes, and the record of the input
//! files it learns from (`inputs.json`), so that a resumed run goes on with the same bytes.

use lflh_core::atomic::{WriteError, write_atomic};
use std::path::{Path, PathBuf};

/// Why a run may not start or resume in a directory.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// An input file cannot be read.
    #[error("{}: {err}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// What the system said.
        err: std::io::Error,
    },
    /// The record cannot be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// `inputs.json` is not a record.
    #[error("{}: not an inputs record: {msg}", path.display())]
    BadRecord {
        /// The record.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// The run was started without an input of this role.
    #[error("{}: this run was started without a {role}; train into another --out", record.display())]
    NewRole {
        /// The record.
        record: PathBuf,
        /// The input's role.
        role: String,
    },
    /// An input's bytes differ from the ones the run started on.
    #[error(
        "{}: not the {role} this run was started on ({} records {was}, with other content); resume with that file or train into another --out",
        path.display(),
        record.display()
    )]
    Changed {
        /// The file given now.
        path: PathBuf,
        /// The input's role.
        role: String,
        /// The record.
        record: PathBuf,
        /// The file the run was started on.
        was: String,
    },
}

/// Whether a training run into `out` (checkpoint directory `ckpt`) resumes: `resume` asked
/// and a checkpoint there. Tells `notice` when `resume` finds nothing to resume, and records
/// or checks the run's input files ([`check_inputs`]) unless a fresh run would be refused for
/// the checkpoint already there.
pub fn start_or_resume(
    out: &Path,
    ckpt: &Path,
    resume: bool,
    inputs: &[(&str, &Path)],
    notice: &mut dyn FnMut(&str),
) -> Result<bool, RunDirError> {
    let resuming = resume && ckpt.join("state.json").exists();
    if resume && !resuming {
        notice(&format!(
            "--resume: no checkpoint in {}; starting a new run",
            out.display()
        ));
    }
    if resuming || !ckpt.exists() {
        check_inputs(out, inputs, resuming, notice)?;
    }
    Ok(resuming)
}

/// The input files a training run in `out` learns from, recorded in `out/inputs.json` when
/// it starts and checked when it resumes. `inputs` are (role, file) pairs. A fresh run
/// (`resuming` false) records them; a resumed run whose record differs is refused, naming
/// the file; a run started before inputs were recorded resumes, with a warning to `notice`.
pub fn check_inputs(
    out: &Path,
    inputs: &[(&str, &Path)],
    resuming: bool,
    notice: &mut dyn FnMut(&str),
) -> Result<(), RunDirError> {
    let mut now = serde_json::Map::new();
    for (role, p) in inputs {
        let bytes = std::fs::read(p).map_err(|err| RunDirError::Read {
            path: p.to_path_buf(),
            err,
        })?;
        let h = lflh_core::rng::hash_bytes(&bytes);
        now.insert(
            role.to_string(),
            serde_json::json!({ "file": p.display().to_string(), "fnv1a64": format!("{h:016x}") }),
        );
    }
    let record = out.join("inputs.json");
    if !resuming {
        let text = serde_json::to_string_pretty(&serde_json::Value::Object(now))
            .expect("a JSON map serialises");
        return Ok(write_atomic(&record, text.as_bytes())?);
    }
    let Ok(text) = std::fs::read_to_string(&record) else {
        notice(&format!(
            "warning: {} has no inputs.json (made before inputs were recorded): cannot check that the resumed run learns from the same files",
            out.display()
        ));
        return Ok(());
    };
    let was: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| RunDirError::BadRecord {
            path: record.clone(),
            msg: e.to_string(),
        })?;
    for (role, p) in inputs {
        let then = &was[*role];
        if then.is_null() {
            return Err(RunDirError::NewRole {
                record,
                role: role.to_string(),
            });
        }
        if then["fnv1a64"] != now[*role]["fnv1a64"] {
            return Err(RunDirError::Changed {
                path: p.to_path_buf(),
                role: role.to_string(),
                record,
                was: then["file"].as_str().unwrap_or("?").to_string(),
            });
        }
    }
    Ok(())
}
