//! Corpora: presets, deterministic sharded generation, and inspection.

pub mod config;
pub mod config_file;
pub mod export;
pub mod generate;
pub mod inspect;
pub mod reader;
pub mod ros2;
pub mod sequence;
pub mod strip;

pub use config::{CorpusConfig, Modality, Recording, WorldSource};
pub use generate::{GenerateOptions, GenerateReport, generate};
pub use inspect::{InspectReport, inspect};
pub use reader::{CorpusReader, SequenceRef, nearest_in_time, nearest_index_from};

use crate::record::RecordError;

/// Why a corpus could not be generated or read; one line naming what and where.
#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    /// The configuration or the command line is invalid.
    #[error("{0}")]
    Config(String),
    /// A setting is out of range or does not fit the others.
    #[error(transparent)]
    Field(#[from] sim::field::FieldError),
    /// A world could not be loaded.
    #[error(transparent)]
    World(sim::WorldFileError),
    /// A corpus file could not be read or written.
    #[error(transparent)]
    Record(#[from] RecordError),
}

impl CorpusError {
    pub(crate) fn io(path: &std::path::Path, e: std::io::Error) -> Self {
        CorpusError::Record(RecordError::io(path, e))
    }
}
