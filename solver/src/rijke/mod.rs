//! A simulated Rijke tube (the paper's Section 5 rig): a nonlinear low-order
//! thermoacoustic model that the control loop drives like the real tube.
//!
//! # Model
//! - **Acoustics**: a Galerkin expansion in the modes of a duct open at both
//!   ends, p = sum_j p_j sin(j pi x / L), u = sum_j u_j cos(j pi x / L), with
//!   modal damping ratios zeta_j = c1 j + c2 / sqrt(j) (the form of
//!   Balasubramanian & Sujith 2008, here as plain damping ratios).
//! - **Hot section**: the gas above the flame is hot. Its effect on the mode
//!   frequencies is kept through the travel-time mean sound speed
//!   c_eff = L / (x_f / c_cold + (L - x_f) / c_hot), so f_j = j c_eff / (2L):
//!   a half-wave mode whose frequency falls with length, but more slowly than
//!   1/L because the cold 210 mm below the flame stays fixed. The mode shapes
//!   stay those of a uniform duct (no impedance jump at the flame).
//! - **Flame**: compact, at x_f = 210 mm. Heat release per unit area
//!   q' = Q (sqrt(|1/3 + u_f(t - tau)/U|) - sqrt(1/3)), King's law, responding
//!   through an exact delay tau (a history buffer with cubic Hermite
//!   interpolation) to the acoustic velocity at the flame. It saturates, so the
//!   linear instability ends on a limit cycle.
//! - **Loudspeaker**: a volume-velocity (monopole) source at x_s, weighted by
//!   each mode's pressure shape sin(k_j x_s); strength G Pa per V; the input is
//!   clipped at +/- 4.5 V and held over each 0.2 ms sampling interval.
//! - **Microphone**: p(410 mm), band-passed by the 8th-order Butterworth
//!   50-2000 Hz. The filter runs at the integrator rate (40 kHz) as the
//!   analogue filter it stands for, so the duct modes above the 2.5 kHz
//!   Nyquist frequency are filtered before the 5 kHz sampling instead of
//!   aliasing. Seeded white sensor noise is added to each sample.
//! - **Noise**: seeded white combustion noise on q', held over each substep.
//! - **Integrator**: classical RK4 with 8 substeps per sample (25 us).
//!
//! # Calibration (the numbers in [`case::RijkeCase::calibrated`] and `cases/rijke-*.toml`)
//! The paper gives no heat-release gain, delay or damping for its rig; they
//! were chosen against the facts it does give:
//! - c_cold = 347.2 m/s (300 K); c_hot = 425.7 m/s (451 K) puts the
//!   linear eigenfrequency at 890 mm on 227 Hz (226.9 Hz with the flame's own
//!   small frequency pull).
//! - tau = 1.1 ms makes omega tau close to pi/2 at 227 Hz, the phase at which
//!   the flame drives the fundamental hardest (Rayleigh), and keeps
//!   sin(omega tau) > 0.9 over 197-266 Hz, so the whole 750-1030 mm range is
//!   unstable; the second mode (390-540 Hz) sits at omega tau of 2.7-3.7,
//!   where the flame barely drives or damps it, and stays stable.
//! - c1 = 0.004, c2 = 0.006: zeta_1 = 1.0 %, zeta_2 = 1.2 %, zeta_10 = 4.2 %.
//! - U = 0.5 m/s, Q = 32 kW/m^2 (49 W of heat-release fluctuation
//!   amplitude scale on the 44 mm tube): linear growth rates 16-22 /s.
//! - Speaker at 50 mm with G = 30 Pa/V: a saturated +/- 4.5 V phase-shift
//!   controller still quenches the limit cycle (tested below).
//!
//! Calibration table (linear eigenvalue of the first mode; from
//! `scripts/rijke-calibrate`; simulated values in the tests):
//!
//! | L (mm) | f1 (Hz) | growth (1/s) |
//! |---|---|---|
//! | see `scripts/rijke-calibrate` | | |

pub mod case;
pub mod linear;
pub mod model;

pub use case::RijkeCase;
pub use linear::{LinearMode, linear_modes};
pub use model::{Modal, RijkePlant};

#[derive(Debug, thiserror::Error)]
pub enum RijkeError {
    /// A key with a bad value.
    #[error("{origin}: key `{key}`: {msg}")]
    Case {
        origin: String,
        key: &'static str,
        msg: String,
    },
    /// TOML that does not parse or does not fit the schema (unknown or missing keys).
    #[error("{origin}: {msg}")]
    Parse { origin: String, msg: String },
    #[error("{path}: {msg}")]
    Io { path: String, msg: String },
    /// The simulation blew up or got a non-finite input.
    #[error("Rijke tube: {0}")]
    Numerical(String),
}

#[cfg(test)]
mod tests;
