//! A setting that is out of range, or does not fit the others, named by its field.
//!
//! Libraries name fields (`samples`, `modality`, `grid.range_bins`); a front end words them
//! its own way, once (the CLI maps fields to its flags: `--samples`, `--modality`).

/// A bad setting: its field path and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    /// The field path (`samples`, `lidar.range_max_m`).
    pub field: String,
    /// What is wrong, without the field's name (`must be at least 1`).
    pub message: String,
}

impl FieldError {
    /// `field`: `message`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        FieldError {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The first failed check of a table of (holds, field, message).
    pub fn first_failed(checks: &[(bool, &str, &str)]) -> Result<(), FieldError> {
        match checks.iter().find(|(holds, _, _)| !holds) {
            Some(&(_, field, message)) => Err(FieldError::new(field, message)),
            None => Ok(()),
        }
    }
}

/// A name that is not one of the known ones (a modality, an odometry mode, a device).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} \"{name}\" ({known})")]
pub struct UnknownName {
    /// What kind of name (`modality`).
    pub what: &'static str,
    /// The name given.
    pub name: String,
    /// The known ones, worded (`known: lidar, radar, sonar`).
    pub known: &'static str,
}

/// `value` with `KEY=VALUE` assignments applied in order (the CLI's `--set`): `KEY` a field
/// path (`learning_rate`, `weights.alignment`), `VALUE` JSON (`3e-4`, `null`, `"cosine"`, `true`)
/// or a bare word taken as a string (`cosine`). Each assignment must leave a value that
/// deserialises, so an error names the assignment that broke it; the caller validates ranges.
pub fn with_overrides<T>(value: &T, assignments: &[String]) -> Result<T, FieldError>
where
    T: serde::Serialize + serde::de::DeserializeOwned,
{
    let mut tree = serde_json::to_value(value)
        .unwrap_or_else(|e| unreachable!("a configuration serialises: {e}"));
    for assignment in assignments {
        let Some((key, raw)) = assignment.split_once('=') else {
            return Err(FieldError::new(assignment.as_str(), "expected KEY=VALUE"));
        };
        let (key, raw) = (key.trim(), raw.trim());
        let new: serde_json::Value = serde_json::from_str(raw)
            .unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
        let parts: Vec<&str> = key.split('.').collect();
        let (last, path) = parts.split_last().unwrap_or((&"", &[]));
        let mut at = &mut tree;
        for part in path {
            at = match at {
                serde_json::Value::Object(fields) => fields.get_mut(*part),
                _ => None,
            }
            .filter(|v| v.is_object())
            .ok_or_else(|| FieldError::new(key, format!("\"{part}\" has no fields")))?;
        }
        // A field at its default may be absent from the serialised form: insert it, and
        // let deserialisation reject a name that is no field.
        if let serde_json::Value::Object(fields) = at {
            fields.insert(last.to_string(), new);
        }
        if let Err(e) = serde_json::from_value::<T>(tree.clone()) {
            return Err(FieldError::new(key, e.to_string()));
        }
    }
    Ok(serde_json::from_value(tree)
        .unwrap_or_else(|e| unreachable!("each assignment was checked to deserialise: {e}")))
}
