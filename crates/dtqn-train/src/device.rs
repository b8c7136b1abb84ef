//! The one place that names a backend.

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// Which backend runs the networks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    /// burn-flex on the CPU (the default).
    #[default]
    Flex,
    /// burn-wgpu (needs the `wgpu` cargo feature of `dtqn-train`).
    Wgpu,
}

impl DeviceChoice {
    /// The plain (non-autodiff) device.
    pub fn device(self) -> anyhow::Result<Device> {
        match self {
            Self::Flex => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(not(feature = "wgpu"))]
            Self::Wgpu => anyhow::bail!(
                "this build has no wgpu backend; rebuild with `--features dtqn-train/wgpu`"
            ),
        }
    }
}

impl std::fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Flex => "flex",
            Self::Wgpu => "wgpu",
        })
    }
}
