//! The run folder: where each step writes, and the markers of finished steps.

use crate::evaluate::Step;
use crate::plan::Plan;
use crate::{ReproduceError, io_error};
use serde::Serialize;
use serde_json::{Value, json};
use sha2::{Digest, Sha256};
use sim::field::FieldError;
use std::path::{Path, PathBuf};

/// The file naming a run folder's scale and seed, written first.
const IDENTITY_FILE: &str = "reproduce-run.json";

/// A reproduction's run folder.
#[derive(Debug)]
pub(crate) struct Store {
    root: PathBuf,
}

impl Store {
    /// Opens `root` for `plan`: a new or empty folder, or one holding this scale and seed's
    /// run; anything else is an error naming what it holds.
    pub(crate) fn open(root: &Path, plan: &Plan) -> Result<Self, ReproduceError> {
        let identity = json!({
            "format": crate::RECORD_FORMAT,
            "scale": plan.scale,
            "seed": plan.seed,
        });
        let file = root.join(IDENTITY_FILE);
        if file.exists() {
            let text = std::fs::read_to_string(&file).map_err(|e| io_error(&file, e))?;
            let held: Value = serde_json::from_str(&text).map_err(|e| io_error(&file, e))?;
            if held != identity {
                let message = format!(
                    "{}: holds another reproduction's artefacts (scale {}, seed {}); choose a new folder",
                    root.display(),
                    held["scale"],
                    held["seed"]
                );
                return Err(FieldError::new("out", message).into());
            }
        } else if std::fs::read_dir(root).is_ok_and(|mut d| d.next().is_some()) {
            let message = format!(
                "{}: holds files that bindsim reproduce did not write; choose a new folder",
                root.display()
            );
            return Err(FieldError::new("out", message).into());
        }
        let store = Store {
            root: root.to_path_buf(),
        };
        std::fs::create_dir_all(store.steps_dir()).map_err(|e| io_error(root, e))?;
        store.write_json(&file, &identity)?;
        Ok(store)
    }

    pub(crate) fn corpora_dir(&self) -> PathBuf {
        self.root.join("corpora")
    }

    pub(crate) fn runs_dir(&self) -> PathBuf {
        self.root.join("runs")
    }

    pub(crate) fn predictions_dir(&self) -> PathBuf {
        self.root.join("predictions")
    }

    pub(crate) fn slam_dir(&self) -> PathBuf {
        self.root.join("slam")
    }

    pub(crate) fn steps_dir(&self) -> PathBuf {
        self.root.join("steps")
    }

    fn marker(&self, id: &str) -> PathBuf {
        self.steps_dir().join(format!("{id}.json"))
    }

    /// The digest of what `step` is asked to do: its settings and its inputs' digests.
    pub(crate) fn digest(&self, plan: &Plan, step: &Step) -> Result<String, ReproduceError> {
        let mut inputs = Vec::new();
        for id in step.inputs(plan) {
            let marker = self.marker(&id);
            let held = read_marker(&marker)?;
            inputs.push(held.map(|m| m["digest"].clone()).unwrap_or(Value::Null));
        }
        let settings = json!({ "settings": step.settings(plan), "inputs": inputs });
        let mut hash = Sha256::new();
        hash.update(settings.to_string().as_bytes());
        Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
    }

    /// Whether every step `step` reads is done (its marker present).
    pub(crate) fn inputs_done(&self, plan: &Plan, step: &Step) -> Result<bool, ReproduceError> {
        for id in step.inputs(plan) {
            if read_marker(&self.marker(&id))?.is_none() {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// What a finished step measured, if its marker holds `digest`.
    pub(crate) fn done(&self, id: &str, digest: &str) -> Result<Option<Value>, ReproduceError> {
        Ok(read_marker(&self.marker(id))?
            .filter(|m| m["digest"] == digest)
            .map(|m| m["measured"].clone()))
    }

    /// Marks `id` finished with `digest`, keeping what it measured.
    pub(crate) fn mark(
        &self,
        id: &str,
        digest: &str,
        measured: &Value,
    ) -> Result<(), ReproduceError> {
        let marker = json!({ "step": id, "digest": digest, "measured": measured });
        self.write_json(&self.marker(id), &marker)
    }

    /// Writes `value` as pretty JSON, atomically (a temporary file renamed into place).
    pub(crate) fn write_json(
        &self,
        path: &Path,
        value: &impl Serialize,
    ) -> Result<(), ReproduceError> {
        let text = serde_json::to_string_pretty(value).map_err(|e| io_error(path, e))?;
        write_atomic(path, text.as_bytes())
    }
}

/// Writes `bytes` to `path` through a temporary file beside it, so a killed run never leaves
/// a half-written file under the final name.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReproduceError> {
    sim::files::write_atomic(path, bytes).map_err(|e| io_error(path, e))
}

fn read_marker(path: &Path) -> Result<Option<Value>, ReproduceError> {
    match std::fs::read_to_string(path) {
        Ok(text) => match serde_json::from_str::<Value>(&text) {
            Ok(v) => Ok(Some(v)),
            // A marker is written atomically; an unreadable one is redone, not trusted.
            Err(_) => Ok(None),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io_error(path, e)),
    }
}
