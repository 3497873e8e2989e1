//! The faults bindsim injects: each one's id, the physical parameter its severity sets, the
//! severity table, its default time process and its source.
//!
//! Severity 0 is off (byte-identical to a clean run); 1–5 read the fault's parameter from its
//! table, in the spirit of ImageNet-C's five levels (Hendrycks & Dietterich, "Benchmarking
//! neural network robustness to common corruptions and perturbations", ICLR 2019) and of the
//! LiDAR corruption suites built on it (Dong et al., "Benchmarking robustness of 3D object
//! detection to common corruptions in autonomous driving", CVPR 2023; Kong et al., "Robo3D",
//! ICCV 2023), but injected where the physics happens rather than on finished point clouds.

use super::process::Process;

/// Where a fault enters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// The LiDAR's returns, per beam.
    Lidar,
    /// The wheel odometry's increments.
    Odometry,
    /// The messages' stamps and delivery.
    Timing,
    /// The sensor's mount on the robot.
    Mounting,
    /// The radar's IF samples (and its propagation paths, for the radome and multipath).
    Radar,
    /// The sonar's echoes, microphones and noise.
    Sonar,
}

impl Layer {
    /// The sensor whose own faults the layer holds (none for odometry, timing, mounting).
    pub fn sensor(self) -> Option<crate::Modality> {
        match self {
            Layer::Lidar => Some(crate::Modality::Lidar),
            Layer::Radar => Some(crate::Modality::Radar),
            Layer::Sonar => Some(crate::Modality::Sonar),
            Layer::Odometry | Layer::Timing | Layer::Mounting => None,
        }
    }

    /// Whether its faults act inside the measurement (the radar's IF samples, the sonar's
    /// echoes), so only while a corpus is generated, not on finished scans.
    pub fn is_measured(self) -> bool {
        matches!(self, Layer::Radar | Layer::Sonar)
    }

    /// The id prefix (`lidar`, `odometry`, `timing`, `mounting`, `radar`, `sonar`).
    pub fn name(self) -> &'static str {
        match self {
            Layer::Lidar => "lidar",
            Layer::Odometry => "odometry",
            Layer::Timing => "timing",
            Layer::Mounting => "mounting",
            Layer::Radar => "radar",
            Layer::Sonar => "sonar",
        }
    }
}

/// Every fault, by id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FaultId {
    LidarDropout,
    LidarBlockedSector,
    LidarRangeNoise,
    LidarCrosstalk,
    LidarSmoke,
    LidarStale,
    LidarMotionSkew,
    LidarGlass,
    OdometrySlip,
    OdometryScale,
    OdometryHeadingDrift,
    OdometryNoise,
    OdometryStuck,
    TimingFrameDrops,
    TimingClockOffset,
    TimingClockDrift,
    TimingStampJitter,
    TimingOutOfOrder,
    MountingYaw,
    MountingOffset,
    RadarInterference,
    RadarGhosts,
    RadarNoiseFigure,
    RadarDeadChannel,
    RadarPhaseError,
    RadarAdcClipping,
    RadarRadomeFilm,
    RadarMultipath,
    SonarDeadMics,
    SonarForeignEmitter,
    SonarNoise,
    SonarWind,
    SonarSpeedOfSound,
}

/// What the catalogue says of one fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    pub id: FaultId,
    /// `layer.name`, as specs write it.
    pub name: &'static str,
    pub layer: Layer,
    /// The physical parameter the severity sets.
    pub parameter: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// The parameter at severities 1–5.
    pub severities: [f64; 5],
    /// When it acts unless a spec says otherwise.
    pub process: Process,
    /// What it does, and where its model and numbers come from.
    pub source: &'static str,
}

impl Fault {
    /// Whether it acts inside a measurement (the radar's, the sonar's, the LiDAR's ray
    /// casting), so only while a world is measured: a corpus being generated, a world driven
    /// by `slam` or `stress`; never on recorded scans.
    pub fn is_measured(&self) -> bool {
        self.layer.is_measured() || self.id == FaultId::LidarGlass
    }

    /// The parameter at `severity` (1–5).
    pub fn parameter_at(&self, severity: u8) -> f64 {
        self.severities[usize::from(severity.clamp(1, 5)) - 1]
    }
}

/// Bursts of about a second, a tenth of the time (Gilbert–Elliott; `process.rs`).
const BURSTS: Process = Process::Bursts {
    mean_burst_s: 1.0,
    duty: 0.1,
};

/// The catalogue, in the order `bindsim faults list` prints it.
pub const CATALOGUE: [Fault; 33] = [
    Fault {
        id: FaultId::LidarDropout,
        name: "lidar.dropout",
        layer: Layer::Lidar,
        parameter: "share of returns lost, each beam independently",
        unit: "%",
        severities: [5.0, 10.0, 20.0, 35.0, 50.0],
        process: Process::Always,
        source: "random point dropout (Dong et al. CVPR 2023 'density decrease'; Robo3D 'beam missing')",
    },
    Fault {
        id: FaultId::LidarBlockedSector,
        name: "lidar.blocked_sector",
        layer: Layer::Lidar,
        parameter: "width of a blocked sector (dirt on the window) at a seeded bearing",
        unit: "°",
        severities: [10.0, 20.0, 40.0, 60.0, 90.0],
        process: Process::Always,
        source: "occluded field of view (Dong et al. CVPR 2023 'FOV lost'); the UST's window is one curved cover",
    },
    Fault {
        id: FaultId::LidarRangeNoise,
        name: "lidar.range_noise",
        layer: Layer::Lidar,
        parameter: "extra 1σ Gaussian range noise",
        unit: "mm",
        severities: [10.0, 20.0, 40.0, 70.0, 100.0],
        process: Process::Always,
        source: "UST-20LX accuracy ±40 mm (sensor-reference §3); severity 3 doubles its 3σ",
    },
    Fault {
        id: FaultId::LidarCrosstalk,
        name: "lidar.crosstalk",
        layer: Layer::Lidar,
        parameter: "beams per scan replaced by another LiDAR's pulses, at uniform range",
        unit: "%",
        severities: [0.5, 1.0, 2.0, 4.0, 8.0],
        process: Process::Always,
        source: "a foreign pulse arrives at an unrelated delay, so at a uniform range (Robo3D 'cross-talk')",
    },
    Fault {
        id: FaultId::LidarSmoke,
        name: "lidar.smoke",
        layer: Layer::Lidar,
        parameter: "extinction coefficient of dust or smoke",
        unit: "1/m",
        severities: [0.02, 0.05, 0.1, 0.2, 0.3],
        process: Process::Always,
        source: "two-way transmission exp(-2αr) and near backscatter (Hahner et al., 'Fog simulation on real LiDAR point clouds', ICCV 2021); visibility 3.912/α (Koschmieder)",
    },
    Fault {
        id: FaultId::LidarStale,
        name: "lidar.stale",
        layer: Layer::Lidar,
        parameter: "share of scans that repeat the previous one (driver stuck), in bursts",
        unit: "%",
        severities: [2.0, 5.0, 10.0, 20.0, 40.0],
        process: BURSTS,
        source: "PX4 failure injection 'stuck'; the share is the process's duty",
    },
    Fault {
        id: FaultId::LidarMotionSkew,
        name: "lidar.motion_skew",
        layer: Layer::Lidar,
        parameter: "time over which a scan's beams are taken, uncompensated (the UST: 25 ms per sweep)",
        unit: "ms",
        severities: [5.0, 10.0, 25.0, 50.0, 100.0],
        process: Process::Always,
        source: "intra-scan motion distortion, which deskewing removes (Vizzo et al., KISS-ICP, RA-L 2023)",
    },
    Fault {
        id: FaultId::LidarGlass,
        name: "lidar.glass",
        layer: Layer::Lidar,
        parameter: "share of the beams meeting glass that it mirrors (a phantom of the scene in front, behind the pane)",
        unit: "%",
        severities: [5.0, 10.0, 20.0, 35.0, 50.0],
        process: Process::Always,
        source: "specular reflection off windows and glass partitions (Yang & Wang, 'Dealing with laser scanner failure: mirrors and windows', ICRA 2008): the beam reports the mirrored path's length along its own bearing",
    },
    Fault {
        id: FaultId::OdometrySlip,
        name: "odometry.slip",
        layer: Layer::Odometry,
        parameter: "wheel spin during a slip burst: travel the encoders count beyond the body's",
        unit: "%",
        severities: [10.0, 25.0, 50.0, 100.0, 200.0],
        process: BURSTS,
        source: "non-systematic odometry errors, wheel slippage (Borenstein & Feng, IEEE T-RA 12(6), 1996)",
    },
    Fault {
        id: FaultId::OdometryScale,
        name: "odometry.scale",
        layer: Layer::Odometry,
        parameter: "error of the distance travelled (wrong wheel radius)",
        unit: "%",
        severities: [1.0, 2.0, 5.0, 10.0, 20.0],
        process: Process::Always,
        source: "systematic scale error E_s (Borenstein & Feng 1996)",
    },
    Fault {
        id: FaultId::OdometryHeadingDrift,
        name: "odometry.heading_drift",
        layer: Layer::Odometry,
        parameter: "heading error per metre travelled (unequal wheel diameters)",
        unit: "°/m",
        severities: [0.5, 1.0, 2.0, 5.0, 10.0],
        process: Process::Always,
        source: "systematic wheel-diameter error E_d curves a straight path (Borenstein & Feng 1996)",
    },
    Fault {
        id: FaultId::OdometryNoise,
        name: "odometry.noise",
        layer: Layer::Odometry,
        parameter: "1σ random error of each increment: that share of its distance in x and y, of its turn in heading, plus 0.01 rad/m × (share / 5 %) of its distance",
        unit: "%",
        severities: [1.0, 2.0, 5.0, 10.0, 20.0],
        process: Process::Always,
        source: "the noisy odometry of SLAM benchmarks on corrected logs (Kümmerle et al., 'On measuring the accuracy of SLAM algorithms', Auton. Robots 27(4), 2009); severity 3 is 5 % of distance, 5 % of rotation + 0.01 rad/m",
    },
    Fault {
        id: FaultId::OdometryStuck,
        name: "odometry.stuck",
        layer: Layer::Odometry,
        parameter: "share of time the reading is frozen, in bursts (then it jumps on)",
        unit: "%",
        severities: [2.0, 5.0, 10.0, 20.0, 40.0],
        process: BURSTS,
        source: "PX4 failure injection 'stuck'; MIT CSAIL's log repeats readings for a second",
    },
    Fault {
        id: FaultId::TimingFrameDrops,
        name: "timing.frame_drops",
        layer: Layer::Timing,
        parameter: "share of scans never delivered, in bursts",
        unit: "%",
        severities: [2.0, 5.0, 10.0, 20.0, 40.0],
        process: BURSTS,
        source: "PX4 failure injection 'off'/'intermittent'; bursty loss as a Gilbert–Elliott channel",
    },
    Fault {
        id: FaultId::TimingClockOffset,
        name: "timing.clock_offset",
        layer: Layer::Timing,
        parameter: "the scans' clock ahead of the odometry's",
        unit: "ms",
        severities: [5.0, 10.0, 25.0, 50.0, 100.0],
        process: Process::Always,
        source: "temporal misalignment between sensors (Dong et al. CVPR 2023; Furgale et al., 'Unified temporal and spatial calibration', IROS 2013)",
    },
    Fault {
        id: FaultId::TimingClockDrift,
        name: "timing.clock_drift",
        layer: Layer::Timing,
        parameter: "rate error of the scans' clock against the odometry's",
        unit: "ppm",
        severities: [100.0, 300.0, 1000.0, 3000.0, 10000.0],
        process: Process::Always,
        source: "an unsynchronised crystal runs tens to hundreds of ppm off; higher severities stand for a wrong rate setting",
    },
    Fault {
        id: FaultId::TimingStampJitter,
        name: "timing.stamp_jitter",
        layer: Layer::Timing,
        parameter: "1σ Gaussian error of each scan's stamp",
        unit: "ms",
        severities: [1.0, 2.0, 5.0, 10.0, 20.0],
        process: Process::Always,
        source: "stamping on arrival through a loaded host (PX4 failure injection 'delayed')",
    },
    Fault {
        id: FaultId::TimingOutOfOrder,
        name: "timing.out_of_order",
        layer: Layer::Timing,
        parameter: "share of scans delivered after their successor",
        unit: "%",
        severities: [1.0, 2.0, 5.0, 10.0, 20.0],
        process: Process::Always,
        source: "MCAP and ROS bags allow log times out of order; a consumer must not assume otherwise",
    },
    Fault {
        id: FaultId::MountingYaw,
        name: "mounting.yaw",
        layer: Layer::Mounting,
        parameter: "the sensor turned on its mount from where the calibration says",
        unit: "°",
        severities: [0.5, 1.0, 2.0, 5.0, 10.0],
        process: Process::Always,
        source: "spatial misalignment (Dong et al. CVPR 2023); extrinsic calibration error (Furgale et al. 2013)",
    },
    Fault {
        id: FaultId::MountingOffset,
        name: "mounting.offset",
        layer: Layer::Mounting,
        parameter: "the sensor moved forward on its mount from where the calibration says",
        unit: "cm",
        severities: [1.0, 2.0, 5.0, 10.0, 20.0],
        process: Process::Always,
        source: "spatial misalignment (Dong et al. CVPR 2023); extrinsic calibration error (Furgale et al. 2013)",
    },
    Fault {
        id: FaultId::RadarInterference,
        name: "radar.interference",
        layer: Layer::Radar,
        parameter: "noise-floor rise after the range FFT from another radar's crossing chirp: a glitch over 1 % of each chirp's IF samples, at a seeded bearing and an unrelated time per chirp",
        unit: "dB",
        severities: [4.0, 10.0, 14.0, 20.0, 24.0],
        process: Process::Always,
        source: "TI SWRA662 (Yang & Mani, 'Interference mitigation for AWR/IWR devices', 2020) §2.3.1-2.3.2: a crossing chirp is a glitch in the ADC data; Table 2-1's rises for 1 % of the samples at 10, 5 and 1 m, 10 % at 10 and 5 m",
    },
    Fault {
        id: FaultId::RadarGhosts,
        name: "radar.ghosts",
        layer: Layer::Radar,
        parameter: "level above the noise floor of a parallel interferer's ghost (same slope, start offset), at a seeded range and bearing",
        unit: "dB",
        severities: [6.0, 10.0, 15.0, 20.0, 30.0],
        process: Process::Always,
        source: "TI SWRA662 §2.3.3: a parallel interferer beats at a constant frequency, a ghost object; one-way, so its phase between TX1's and TX3's chirps is unrelated",
    },
    Fault {
        id: FaultId::RadarNoiseFigure,
        name: "radar.noise_figure",
        layer: Layer::Radar,
        parameter: "rise of the receiver's noise figure (a degraded LNA, a hot board)",
        unit: "dB",
        severities: [1.0, 3.0, 6.0, 10.0, 15.0],
        process: Process::Always,
        source: "thermal noise power kTB·F (Friis); the IWR1443 datasheet's noise figure is about 15 dB at 76-77 GHz",
    },
    Fault {
        id: FaultId::RadarDeadChannel,
        name: "radar.dead_channel",
        layer: Layer::Radar,
        parameter: "virtual channels of the 8 that output nothing, seeded once per run",
        unit: "channels",
        severities: [1.0, 2.0, 3.0, 4.0, 6.0],
        process: Process::Always,
        source: "a broken RX path (or TX: 4 channels); the angle response becomes the array factor of the elements left (Balanis, 'Antenna theory', ch. 6)",
    },
    Fault {
        id: FaultId::RadarPhaseError,
        name: "radar.phase_error",
        layer: Layer::Radar,
        parameter: "1σ phase error of each virtual channel, drawn once per run (calibration lost)",
        unit: "°",
        severities: [5.0, 10.0, 20.0, 40.0, 60.0],
        process: Process::Always,
        source: "the mmWave SDK multiplies each channel by a measured calibration vector (compRangeBiasAndRxChanPhase); a boresight peak keeps |Σ exp(jφ)|²/64 of its power",
    },
    Fault {
        id: FaultId::RadarAdcClipping,
        name: "radar.adc_clipping",
        layer: Layer::Radar,
        parameter: "IF gain above the nominal setting, whose ADC full scale sits 12 dB above the frame's IF RMS: I and Q clip",
        unit: "dB",
        severities: [3.0, 6.0, 9.0, 12.0, 15.0],
        process: Process::Always,
        source: "ADC saturation (TI SWRA553, 'Programming chirp parameters in TI radar devices', IF gain); on Gaussian IF a share erfc(10^(headroom/20)) of I and Q values clips",
    },
    Fault {
        id: FaultId::RadarRadomeFilm,
        name: "radar.radome_film",
        layer: Layer::Radar,
        parameter: "thickness of a water film on the radome",
        unit: "mm",
        severities: [0.02, 0.05, 0.1, 0.2, 0.3],
        process: Process::Always,
        source: "two-way transmission through a lossy slab at normal incidence (Fabry-Perot; 4.0, 8.8, 14.5, 21.6, 26.5 dB), water at 77 GHz and 20 °C ε = 8.8 - 15.9j (Liebe, Hufford & Manabe, Int. J. Infrared Millim. Waves 12(7), 1991)",
    },
    Fault {
        id: FaultId::RadarMultipath,
        name: "radar.multipath",
        layer: Layer::Radar,
        parameter: "extra amplitude gain on every bounce of a multipath path (wet or metal surroundings)",
        unit: "dB",
        severities: [2.0, 4.0, 6.0, 9.0, 12.0],
        process: Process::Always,
        source: "the image method's bounce paths (radar/multipath.rs), each reflection |Γ| raised above the material table's drywall and wood",
    },
    Fault {
        id: FaultId::SonarDeadMics,
        name: "sonar.dead_mics",
        layer: Layer::Sonar,
        parameter: "microphones of the 32 that output nothing, seeded once per run",
        unit: "mics",
        severities: [1.0, 2.0, 4.0, 8.0, 16.0],
        process: Process::Always,
        source: "a failed MEMS microphone; delay-and-sum over the rest: the beam's peak falls by 20 log10(live/32), its sidelobes rise, the noise by 10 log10(live/32)",
    },
    Fault {
        id: FaultId::SonarForeignEmitter,
        name: "sonar.foreign_emitter",
        layer: Layer::Sonar,
        parameter: "level above the noise of another emitter's call, at a seeded bearing and an unrelated delay each frame",
        unit: "dB",
        severities: [6.0, 12.0, 20.0, 30.0, 40.0],
        process: Process::Always,
        source: "crosstalk between ultrasonic sensors firing unsynchronised (Borenstein & Koren, 'Error eliminating rapid ultrasonic firing', IEEE T-RA 11(1), 1995); a call like ours matched-filters into a point",
    },
    Fault {
        id: FaultId::SonarNoise,
        name: "sonar.noise",
        layer: Layer::Sonar,
        parameter: "broadband ultrasonic noise above the ambient (air jets, ventilation, machinery)",
        unit: "dB",
        severities: [3.0, 6.0, 10.0, 15.0, 20.0],
        process: Process::Always,
        source: "the noise floor's amplitude scaled by 10^(dB/20) in every cell",
    },
    Fault {
        id: FaultId::SonarWind,
        name: "sonar.wind",
        layer: Layer::Sonar,
        parameter: "1σ log-amplitude fluctuation of each echo from frame to frame (turbulent scintillation)",
        unit: "dB",
        severities: [1.0, 2.0, 3.0, 5.0, 8.0],
        process: Process::Always,
        source: "log-normal amplitude fluctuations of sound through turbulence (Ostashev & Wilson, 'Acoustics in moving inhomogeneous media', 2nd ed., CRC 2015)",
    },
    Fault {
        id: FaultId::SonarSpeedOfSound,
        name: "sonar.speed_of_sound",
        layer: Layer::Sonar,
        parameter: "air warmer than the configured temperature, which sets the assumed speed of sound",
        unit: "°C",
        severities: [2.0, 5.0, 10.0, 15.0, 25.0],
        process: Process::Always,
        source: "c ∝ √T for an ideal gas (343.2 m/s at 20 °C): echoes read at ranges × c_assumed/c_true and at sin θ × c_assumed/c_true",
    },
];

/// The catalogue's entry for `id`.
pub fn fault(id: FaultId) -> &'static Fault {
    CATALOGUE
        .iter()
        .find(|f| f.id == id)
        .unwrap_or_else(|| unreachable!("every id is catalogued"))
}

/// The catalogue's entry named `name` (`lidar.dropout`).
pub fn by_name(name: &str) -> Option<&'static Fault> {
    CATALOGUE.iter().find(|f| f.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fault_is_catalogued_once_with_increasing_severities() {
        for (i, f) in CATALOGUE.iter().enumerate() {
            assert_eq!(fault(f.id).name, f.name);
            assert!(f.name.starts_with(f.layer.name()), "{}", f.name);
            assert!(
                f.severities.windows(2).all(|w| w[0] < w[1]) && f.severities[0] > 0.0,
                "{}",
                f.name
            );
            assert!(
                CATALOGUE[..i]
                    .iter()
                    .all(|g| g.name != f.name && g.id != f.id)
            );
        }
    }
}
