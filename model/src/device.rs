//! Run-time backend selection. Never `Device::default()`: it prefers any compiled-in GPU.

use burn::tensor::Device;

/// A compute device the user can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceKind {
    /// The pure-Rust `flex` CPU backend (SIMD, rayon).
    Cpu,
    /// CUDA device 0 (`--features cuda`).
    Cuda,
    /// The default wgpu adapter (`--features wgpu`).
    Wgpu,
}

impl std::str::FromStr for DeviceKind {
    type Err = sim::field::UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" => Ok(DeviceKind::Cpu),
            "cuda" => Ok(DeviceKind::Cuda),
            "wgpu" => Ok(DeviceKind::Wgpu),
            other => Err(sim::field::UnknownName {
                what: "device",
                name: other.to_string(),
                known: "known: cpu, cuda, wgpu",
            }),
        }
    }
}

/// The inference device for `kind`, or why this build cannot provide it.
pub fn select(kind: DeviceKind) -> Result<Device, sim::field::FieldError> {
    match kind {
        DeviceKind::Cpu => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        DeviceKind::Cuda => Ok(Device::cuda(0)),
        #[cfg(feature = "wgpu")]
        DeviceKind::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        #[allow(unreachable_patterns)]
        other => Err(sim::field::FieldError::new(
            "device",
            format!(
                "{}: this binary was built without the `{}` feature (rebuild with `cargo build --release --features {}`)",
                other.name(),
                other.name(),
                other.name()
            ),
        )),
    }
}

impl DeviceKind {
    /// Its command-line name.
    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Cpu => "cpu",
            DeviceKind::Cuda => "cuda",
            DeviceKind::Wgpu => "wgpu",
        }
    }
}
