//! The Rijke chain's settings (not case keys: they say how the paper's
//! procedure is run, not what the rig is).

use serde::Serialize;

/// `--quick` shortens records and the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    pub quick: bool,
    /// Open-loop run from the case's initial state to the limit cycle, s.
    pub settle_s: f64,
    /// Open-loop limit-cycle record (stage 1, and the open-loop spectra), s.
    pub open_s: f64,
    /// Switch-on time within a closed-loop record, s (the paper: 0.25).
    pub t_on_s: f64,
    /// Closed-loop record after switch-on, s.
    pub closed_s: f64,
    /// Hand-tuned phase-shift controller: uf = gain y(t - delay), V/Pa.
    pub ps_gain_v_per_pa: f64,
    /// Its delay, samples (0.2 ms each).
    pub ps_delay_samples: f64,
    /// A second phase-shift controller for the sweep: the same gain and the
    /// same phase at the design frequency, but a delay longer by whole
    /// periods, so its phase changes fast with frequency (length).
    pub ps_long_delay_samples: f64,
    /// Linearity check: first forcing std, V (halved until the check holds).
    pub lin_std_v: f64,
    /// Linearity check record, s.
    pub lin_s: f64,
    /// Both relative errors must be below this for the check to hold.
    pub lin_tol: f64,
    /// Identification record, s.
    pub id_s: f64,
    /// OCID observer order and number of Markov parameters.
    pub observer_order: usize,
    pub n_markov: usize,
    /// ERA orders: the validation model and the design model (the paper: 150, 8).
    pub orders: [usize; 2],
    /// Order of the second, minimal design (Section 5.4: 2 states).
    pub small_order: usize,
    /// LQG weights: J = sum pc^2 + qu Vc^2 (Qx = C^T C).
    pub qu: f64,
    /// Kalman filter: sensor noise variance (Pa^2) and input process noise variance (V^2).
    pub noise_var: f64,
    pub process_var: f64,
    /// Off-design lengths of stages 6-7 (the paper: 750 and 1030 mm).
    pub off_design_mm: Vec<f64>,
    /// Length sweep (stage 8).
    pub sweep_mm: Vec<f64>,
    /// Lengths identified for the nu-gap (stage 9).
    pub nugap_mm: Vec<f64>,
    /// Identification record per nu-gap length, s, and its observer order.
    pub nugap_id_s: f64,
    pub nugap_observer_order: usize,
    /// Welch segment for all spectra, samples.
    pub segment: usize,
}

impl Settings {
    pub fn new(quick: bool) -> Self {
        let sweep: Vec<f64> = if quick {
            vec![750.0, 820.0, 890.0, 960.0, 1030.0]
        } else {
            (0..=28).map(|i| 750.0 + 10.0 * i as f64).collect()
        };
        Settings {
            quick,
            settle_s: 1.0,
            open_s: if quick { 0.6 } else { 1.0 },
            t_on_s: 0.25,
            closed_s: if quick { 0.6 } else { 1.0 },
            // Hand-tuned on a grid (gain 0.01-0.1 V/Pa, delay 0-21 samples):
            // only 0.02 V/Pa with 2-3 samples quenches 890 mm; higher gains
            // lose to the saturation or other modes.
            ps_gain_v_per_pa: 0.02,
            ps_delay_samples: 2.0,
            // Same phase at 227 Hz, two periods (2 x 22 samples) later.
            ps_long_delay_samples: 46.0,
            lin_std_v: 0.5,
            lin_s: if quick { 0.5 } else { 1.0 },
            lin_tol: 0.05,
            id_s: if quick { 3.0 } else { 10.0 },
            // ERA at 150 states needs an observer of at least that order.
            observer_order: if quick { 155 } else { 160 },
            n_markov: 400,
            orders: [150, 8],
            small_order: 2,
            // The paper's qu = 5e5 is, with this plant's Pa/V scaling, in the
            // expensive-control limit: the regulator only mirrors the unstable
            // pole (closed-loop radius 0.99584 = exp(-20.6 dt)), so the tube
            // decays at the open-loop growth rate, 0.35 s to the noise at 890
            // mm and 0.79 s at 1030 mm (peak reduction there 18.7 dB over our
            // window). 1e4 is the largest of 5e5, 5e4, 1e4, 2e3 that gives
            // >= 40 dB at 750, 890 and 1030 mm (`--qu 5e5` reruns the paper's).
            qu: 1.0e4,
            noise_var: 4e-4,
            process_var: 1.0,
            off_design_mm: vec![750.0, 1030.0],
            nugap_mm: if quick {
                vec![750.0, 890.0, 1030.0]
            } else {
                sweep.clone()
            },
            sweep_mm: sweep,
            nugap_id_s: if quick { 2.0 } else { 4.0 },
            nugap_observer_order: 40,
            segment: 1024,
        }
    }
}
