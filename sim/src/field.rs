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
