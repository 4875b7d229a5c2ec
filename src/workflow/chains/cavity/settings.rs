//! The cavity chain's settings: the case's `[reproduce]` table.

use serde::{Deserialize, Serialize};

/// The chain's settings: the case's `[reproduce]` table. Times in D/a_inf.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Mach numbers of the open-loop runs and of the regulator sweep (the
    /// case's own Mach number, the design point, is always included).
    pub machs: Vec<f64>,
    /// DNS runs at a time (each gets cores / jobs threads).
    pub jobs: usize,
    /// Open-loop run length: start to the limit cycle, where branches start.
    pub open_t: f64,
    /// Open-loop record length for the spectra: past `open_t`, where the
    /// branches start, each open-loop run continues in runs/open-M*-record
    /// (default: `open_t`, no continuation). The reductions compare one
    /// Welch segment length of open and closed loop, so a record shorter
    /// than `segment` after its limit cycle lowers the resolution.
    pub open_record_t: Option<f64>,
    /// Measurement noise variance, (rho_inf a_inf^2)^2 (the paper's 7.5e-7).
    pub noise_var: f64,
    pub noise_seed: u64,
    /// "dynamic_phasor" (the paper's stabilizer) or "none" (an open-loop
    /// stable case: identify with OKID from open-loop forcing).
    pub stabilizer: String,
    /// Dynamic-phasor modes, as in `[control.feedback]` (frequencies in
    /// cycles per D/a_inf).
    pub phasor_modes: Vec<toml::Table>,
    /// Phasor switch-on time in its branch (warm start before it).
    pub phasor_t_on: f64,
    /// Phasor branch length.
    pub phasor_t: f64,
    /// White-noise forcing std (body-force amplitude) and optional band
    /// (a_inf/D; default: white up to the Nyquist frequency). OKID/OCID
    /// need broadband input: with a band-limited forcing the Markov
    /// parameters are undetermined out of band (measured: the 8-state model
    /// then sits at St 14, outside a [0.02, 1] band).
    pub forcing_std: f64,
    pub forcing_band: Option<[f64; 2]>,
    /// With `forcing_band`: a white floor up to Nyquist under the band, its
    /// std this fraction of the band's (0: none).
    pub forcing_floor: f64,
    /// Extra bands [lo, hi, ratio] on top (a_inf/D; std ratio x the
    /// forcing std): more forcing where the plant's gain is low, so that
    /// its response clears the noise and the intermodulation of the
    /// Rossiter modes there.
    pub forcing_extra: Vec<[f64; 3]>,
    /// Identify again in the loop of a pilot regulator (designed on the
    /// stage-4 model, which is then the pilot): from `refine_t` time units
    /// of the same forcing, the first `refine_skip` left out. Measured on
    /// the fast default: the regulator from a phasor-loop model took M = 0.7
    /// down 11 dB, the one from a regulator-loop model 37 dB.
    pub refine: bool,
    pub refine_t: f64,
    pub refine_skip: f64,
    /// The refined identification's forcing: "bands" (stage 4's) or "snr",
    /// designed from the pilot model G and the pilot regulator K
    /// (`cavity_control::input_design`): PSD proportional to
    /// max(1/|G|^2, |K|^2) over `forcing_band`, so that output and input
    /// clear the sensor noise alike, clipped `refine_shape_range_db` above
    /// its least value; plus the `forcing_floor` up to Nyquist.
    pub refine_forcing: String,
    pub refine_shape_range_db: f64,
    /// With "snr": outside `fit_st_band`, where no model is judged, the
    /// PSD at its least value (weaker, not absent) instead of the rule's.
    pub refine_shape_in_fit_band: bool,
    /// First forcing std of the refined loop's linearity check (halved on
    /// failure; default: `forcing_std`). With "snr" it is the shaped
    /// component's std.
    pub refine_forcing_std: Option<f64>,
    /// Seed of the held-out record's forcing (the identification record
    /// uses 21); 0: no held-out record.
    pub validation_seed: u64,
    /// Observer orders tried; the one whose large model best matches the
    /// held-out record's spectral estimate is kept (empty: `observer_order`).
    pub observer_orders: Vec<usize>,
    /// Where the Bode plot of models and spectral estimate spans (a_inf/D).
    pub fit_band: [f64; 2],
    /// Where the models' fit is measured (St), at which resolution (St),
    /// and the coherence from which a frequency counts as well measured.
    pub fit_st_band: [f64; 2],
    pub fit_st_resolution: f64,
    pub fit_min_coherence: f64,
    /// OCID route: "indirect" (through the closed loop from uw,
    /// `okid::ocid_indirect`) or "direct" (y on the measured u).
    pub ocid: String,
    /// Length of each linearity run, and the largest relative error accepted.
    pub lin_t: f64,
    pub lin_tol: f64,
    /// Halvings of the forcing std tried before giving up.
    pub lin_tries: usize,
    /// Identification record length (the first linearity run, continued),
    /// and the start of it left out of the fit (the stabilizer's restart).
    pub id_t: f64,
    pub id_skip: f64,
    /// Switch-on time of the fresh phasor in each forcing run (stages 3
    /// and 4), warm-started before it. 0 = on at once, cold: its filters then
    /// ring on the absolute pressure for a while (uf std 0.8 over the first
    /// 10 time units on the tiny case); the default chain in README ran so.
    pub forcing_phasor_t_on: f64,
    /// The fresh phasor of each forcing run subtracts the phasor branch's
    /// mean sensor pressure, so it can act at once without ringing (see
    /// `Chain::forcing_control`). Off: the chain of before, which the tiny
    /// case was tuned on.
    pub phasor_offset: bool,
    /// Switch-on time of the regulator in the stage-9 forcing runs (an
    /// open-loop stretch first; on the tiny case, OCID on the LQG-held
    /// loop alone blew up).
    pub nugap_lqg_t_on: f64,
    pub observer_order: usize,
    pub n_markov: usize,
    /// ERA orders: the large model and the design model.
    pub orders: [usize; 2],
    /// LQG: J = sum y^2 + qu u^2, process noise variance at the input.
    pub qu: f64,
    pub process_var: f64,
    /// Actuator L(s): [omega (rad per D/a_inf), zeta, gain].
    pub actuator: [f64; 3],
    /// Regulator switch-on time in its branch, and the branch length.
    pub lqg_t_on: f64,
    pub closed_t: f64,
    /// Closed-loop spectra start this long after switch-on.
    pub settle_t: f64,
    /// Window of the moving RMS for "at the noise level".
    pub noise_window: f64,
    /// Welch segment length (samples) of every spectrum of the chain.
    pub segment: usize,
    /// Off-design Mach numbers identified in stage 9, record length, order.
    pub nugap_machs: Vec<f64>,
    pub nugap_t: f64,
    pub nugap_order: usize,
    /// St band of the band-limited balanced truncation reported beside
    /// ERA's small model (stage 4/4b), and which small model the design
    /// uses: "era" (the paper's) or "band".
    pub band_st: [f64; 2],
    pub small_model: String,
    /// Stage 10: the H-infinity loop-shaping regulator (issue 13) designed on
    /// the design model with the actuator, switched on at every Mach number.
    pub robust: bool,
    /// Its weight W1 (`cavity design --weight` text, rad per D/a_inf).
    pub robust_weight: String,
    /// Scalar gains k of the weight k W1 tried; the design keeps the one
    /// with the largest achieved margin b.
    pub robust_gains: Vec<f64>,
    /// Design-model orders tried for it (ERA on the design model's Markov
    /// parameters; empty: the design model's own order only). With the
    /// gains, the largest achieved b whose loop holds the large model wins.
    pub robust_orders: Vec<usize>,
    pub robust_gamma_factor: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            machs: vec![0.4, 0.5, 0.6, 0.7, 0.8],
            jobs: 2,
            open_t: 130.0,
            open_record_t: None,
            noise_var: 7.5e-7,
            noise_seed: 1,
            stabilizer: "dynamic_phasor".into(),
            phasor_modes: Vec::new(),
            phasor_t_on: 20.0,
            phasor_t: 100.0,
            forcing_std: 2e-2,
            forcing_band: None,
            forcing_floor: 0.0,
            forcing_extra: Vec::new(),
            refine: false,
            refine_t: 800.0,
            refine_skip: 50.0,
            refine_forcing: "bands".into(),
            refine_shape_range_db: 10.0,
            refine_shape_in_fit_band: false,
            refine_forcing_std: None,
            validation_seed: 0,
            observer_orders: Vec::new(),
            fit_band: [0.02, 1.0],
            // The paper's Fig. 5 band and a resolution that separates the
            // Rossiter peaks (St 0.40 and 0.70) by 15 bins.
            fit_st_band: [0.25, 1.2],
            fit_st_resolution: 0.02,
            fit_min_coherence: 0.8,
            ocid: "indirect".into(),
            lin_t: 40.0,
            lin_tol: 0.1,
            lin_tries: 3,
            id_t: 300.0,
            id_skip: 10.0,
            forcing_phasor_t_on: 0.0,
            phasor_offset: false,
            nugap_lqg_t_on: 0.0,
            observer_order: 100,
            n_markov: 400,
            orders: [140, 8],
            qu: 2.5e-3,
            process_var: 1e-4,
            // The paper's omega_L as printed (2 pi rounded: f_L = 1.0).
            #[allow(clippy::approx_constant)]
            actuator: [6.28, 0.3, 1.0],
            lqg_t_on: 5.0,
            closed_t: 100.0,
            settle_t: 40.0,
            noise_window: 10.0,
            segment: 256,
            nugap_machs: vec![0.5, 0.7],
            nugap_t: 150.0,
            nugap_order: 10,
            // Measured on the fast chain's 140-state model: St 0.15-1.6 keeps
            // the three Rossiter peaks at 8 states (commit 74c18ac).
            band_st: [0.15, 1.6],
            small_model: "era".into(),
            robust: true,
            robust_weight: "1".into(),
            // 10^-2 .. 10^2 in 41 steps (10 per decade).
            robust_gains: (0..=40)
                .map(|i| 10f64.powf(-2.0 + 0.1 * i as f64))
                .collect(),
            robust_orders: Vec::new(),
            robust_gamma_factor: 1.1,
        }
    }
}
