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
//!   linear eigenfrequency at 890 mm on 227.1 Hz (the travel-time half-wave
//!   frequency is 227.0 Hz; the flame pulls it by 0.1 Hz) and the limit
//!   cycle on 226.9 Hz.
//! - tau = 1.1 ms makes omega tau close to pi/2 at 227 Hz, the phase at which
//!   the flame drives the fundamental hardest (Rayleigh), and keeps
//!   sin(omega tau) > 0.9 over 197-266 Hz, so the whole 750-1030 mm range is
//!   unstable; the second mode (390-540 Hz) sits at omega tau of 2.7-3.7,
//!   where the flame barely drives or damps it, and stays stable.
//! - c1 = 0.004, c2 = 0.006: zeta_1 = 1.0 %, zeta_2 = 1.2 %, zeta_10 = 4.2 %.
//! - U = 0.5 m/s, Q = 32 kW/m^2 (49 W of heat-release fluctuation
//!   amplitude scale on the 44 mm tube): linear growth rates 16-22 /s.
//! - Speaker at 50 mm with G = 30 Pa/V: at the limit cycle (about 190 Pa
//!   peak at the microphone) a minimum-energy stabilizing gain asks for a few
//!   volts, close to the 4.5 V limit. A saturated phase-shift controller
//!   quenches the cycle by 54-58 dB at 750, 890 and 1030 mm; with G = 5 Pa/V
//!   it still does at 750 and 890 mm but not at 1030 mm, and with 3 Pa/V at
//!   none, so 30 Pa/V leaves a factor of about 4 of authority.
//! - Noise: 200 W/m^2 combustion noise and 0.02 Pa sensor noise leave the
//!   quenched tube at about 0.2 Pa rms, 57 dB below the limit cycle.
//!
//! Calibration table, from `scripts/rijke-calibrate` (the `calibration_table`
//! test): linear = roots of the exact characteristic equation
//! ([`linear::linear_modes`]); simulated = fitted to a noise-free
//! small-amplitude run of the nonlinear model; limit cycle = filtered
//! microphone with the case's noise, 1.2-1.4 s, rms and zero-crossing frequency.
//!
//! | L (mm) | f1 linear (Hz) | growth linear (1/s) | f1 simulated (Hz) | growth simulated (1/s) | f2 (Hz) | growth2 (1/s) | limit cycle (Pa rms) | limit cycle (Hz) |
//! |---|---|---|---|---|---|---|---|---|
//! | 750 | 265.19 | 21.67 | 265.19 | 21.67 | 535.87 | -33.08 | 149.7 | 266.22 |
//! | 790 | 253.03 | 21.93 | 253.03 | 21.93 | 509.45 | -36.28 | 144.5 | 253.63 |
//! | 830 | 241.97 | 21.58 | 241.97 | 21.58 | 485.33 | -37.03 | 139.7 | 242.23 |
//! | 870 | 231.84 | 20.80 | 231.84 | 20.80 | 463.33 | -35.92 | 135.2 | 231.82 |
//! | 890 | 227.08 | 20.29 | 227.08 | 20.29 | 453.06 | -34.86 | 132.5 | 226.95 |
//! | 910 | 222.51 | 19.74 | 222.51 | 19.74 | 443.25 | -33.57 | 130.0 | 222.28 |
//! | 950 | 213.89 | 18.54 | 213.89 | 18.54 | 424.90 | -30.51 | 124.7 | 213.46 |
//! | 990 | 205.91 | 17.26 | 205.91 | 17.26 | 408.08 | -27.14 | 120.6 | 205.30 |
//! | 1030 | 198.49 | 15.97 | 198.49 | 15.97 | 392.62 | -23.71 | 117.3 | 197.71 |
//!
//! # Timing of a sample
//! `measure()` at t_k returns the filtered microphone at t_k plus that
//! sample's sensor noise; `advance(&[v])` holds v (clipped) from t_k to
//! t_{k+1}. The plant's time is in seconds.

pub mod case;
pub mod linear;
pub mod model;

pub use case::{RijkeCase, plant_of};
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
