//! The cavity chain's settings: the case's `[reproduce]` table, typed, so
//! that a bad value fails where the table is read, with its key named.

use anyhow::{Result, anyhow, bail};
use cavity_control::controllers::PhasorMode;
use serde::{Deserialize, Serialize};

/// What holds the loop while the flow is identified (stages 2-4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stabilizer {
    /// The paper's dynamic phasor (`phasor_modes`).
    DynamicPhasor,
    /// None: an open-loop stable case, identified with OKID from open-loop
    /// forcing.
    None,
}

/// The forcing of the refined identification (stage `reidentification`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RefineForcing {
    /// The stage `identification` forcing (band, floor and extra bands).
    Bands,
    /// Designed from the pilot model and regulator for the sensor noise.
    Snr,
}

/// The closed-loop identification route.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OcidRoute {
    /// Through the closed loop from uw (`okid::ocid_indirect`).
    Indirect,
    /// y regressed on the measured u.
    Direct,
}

impl OcidRoute {
    /// The closed-loop route of `identify` (used when a feedback acted).
    pub fn closed_loop(self) -> crate::workflow::pipelines::identify::ClosedLoop {
        use crate::workflow::pipelines::identify::ClosedLoop;
        match self {
            OcidRoute::Indirect => ClosedLoop::Indirect,
            OcidRoute::Direct => ClosedLoop::Direct,
        }
    }
}

/// Which small model the LQG design uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SmallModel {
    /// ERA's at the small order (the paper's).
    Era,
    /// The band-limited balanced truncation of the large model.
    Band,
}

/// A loop-shaping weight as `cavity design --weight` reads it (rad per
/// D/a_inf), checked when the settings are read. Its dt is the chain's,
/// known later; it does not change what parses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct WeightText(String);

impl WeightText {
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The weight as a system sampled every `dt`.
    pub fn system(&self, dt: f64) -> Result<cavity_control::StateSpace> {
        Ok(cavity_control::loop_shaping::parse_weight(&self.0, dt)?)
    }
}

impl TryFrom<String> for WeightText {
    type Error = String;
    fn try_from(text: String) -> std::result::Result<Self, String> {
        cavity_control::loop_shaping::parse_weight(&text, 1.0).map_err(|e| e.to_string())?;
        Ok(WeightText(text))
    }
}

impl From<WeightText> for String {
    fn from(w: WeightText) -> String {
        w.0
    }
}

impl std::fmt::Display for WeightText {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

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
    pub stabilizer: Stabilizer,
    /// Dynamic-phasor modes, as in `[control.feedback]` (frequencies in
    /// cycles per D/a_inf).
    pub phasor_modes: Vec<PhasorMode>,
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
    /// stage `identification` model, which is then the pilot): from `refine_t` time units
    /// of the same forcing, the first `refine_skip` left out. Measured on
    /// the fast default: the regulator from a phasor-loop model took M = 0.7
    /// down 11 dB, the one from a regulator-loop model 37 dB.
    pub refine: bool,
    pub refine_t: f64,
    pub refine_skip: f64,
    /// The refined identification's forcing: "bands" (stage `identification`'s) or "snr",
    /// designed from the pilot model G and the pilot regulator K
    /// (`cavity_control::input_design`): PSD proportional to
    /// max(1/|G|^2, |K|^2) over `forcing_band`, so that output and input
    /// clear the sensor noise alike, clipped `refine_shape_range_db` above
    /// its least value; plus the `forcing_floor` up to Nyquist.
    pub refine_forcing: RefineForcing,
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
    pub ocid: OcidRoute,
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
    /// Switch-on time of the regulator in the stage `nu_gap` forcing runs (an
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
    /// Off-design Mach numbers identified in stage `nu_gap`, record length, order.
    pub nugap_machs: Vec<f64>,
    pub nugap_t: f64,
    pub nugap_order: usize,
    /// St band of the band-limited balanced truncation reported beside
    /// ERA's small model (stages `identification` and `reidentification`), and which small model the design
    /// uses: "era" (the paper's) or "band".
    pub band_st: [f64; 2],
    pub small_model: SmallModel,
    /// Stage `robust`: the H-infinity loop-shaping regulator (issue 13) designed on
    /// the design model with the actuator, switched on at every Mach number.
    pub robust: bool,
    /// Its weight W1 (`cavity design --weight` text, rad per D/a_inf).
    pub robust_weight: WeightText,
    /// Scalar gains k of the weight k W1 tried; the design keeps the one
    /// with the largest achieved margin b.
    pub robust_gains: Vec<f64>,
    /// Design-model orders tried for it (ERA on the design model's Markov
    /// parameters; empty: the design model's own order only). With the
    /// gains, the largest achieved b whose loop holds the large model wins.
    pub robust_orders: Vec<usize>,
    pub robust_gamma_factor: f64,
    /// The envelope stages: models at every Mach number of
    /// `envelope_machs` in the loop of a regulator that holds it, the nu-gap
    /// map, a certified family of at most `envelope_max_regulators`
    /// loop-shaping regulators (stage `robust` weight at each gain of
    /// `envelope_gains`) and its DNS check. Records `envelope_t` long, the
    /// first `envelope_skip` left out (default: the final identification's,
    /// `refine_t`/`refine_skip` with refine, else `id_t`/`id_skip`); models
    /// of `envelope_order` states (default `nugap_order`). Needs `robust`.
    /// The flow released from its holding regulator runs
    /// `envelope_release_t` (default `open_t`) for the tones' growth.
    pub envelope: bool,
    pub envelope_machs: Vec<f64>,
    pub envelope_t: Option<f64>,
    pub envelope_skip: Option<f64>,
    pub envelope_order: Option<usize>,
    pub envelope_gains: Vec<f64>,
    pub envelope_max_regulators: usize,
    pub envelope_release_t: Option<f64>,
    /// The DNS check also halfway between neighbouring grid points.
    pub envelope_between: bool,
}

impl Default for Settings {
    // long: one default per key, in the struct's order.
    fn default() -> Self {
        Settings {
            machs: vec![0.4, 0.5, 0.6, 0.7, 0.8],
            jobs: 2,
            open_t: 130.0,
            open_record_t: None,
            noise_var: 7.5e-7,
            noise_seed: 1,
            stabilizer: Stabilizer::DynamicPhasor,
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
            refine_forcing: RefineForcing::Bands,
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
            ocid: OcidRoute::Indirect,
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
            small_model: SmallModel::Era,
            robust: true,
            robust_weight: WeightText("1".into()),
            // 10^-2 .. 10^2 in 41 steps (10 per decade).
            robust_gains: (0..=40)
                .map(|i| 10f64.powf(-2.0 + 0.1 * i as f64))
                .collect(),
            robust_orders: Vec::new(),
            robust_gamma_factor: 1.1,
            envelope: true,
            envelope_machs: super::stages::envelope_default_grid(),
            envelope_t: None,
            envelope_skip: None,
            envelope_order: None,
            // 10^-1 .. 10^2 in 13 steps (4 per decade).
            envelope_gains: (0..=12)
                .map(|i| 10f64.powf(-1.0 + 0.25 * i as f64))
                .collect(),
            envelope_max_regulators: 3,
            envelope_release_t: None,
            envelope_between: true,
        }
    }
}

/// A finite number above zero (NaN is not).
fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

/// What the range checks expect, for the message that names the bad keys.
const EXPECTED: &str = "jobs >= 1, positive times and std, open_record_t >= open_t, \
     id_t > lin_t, closed_t > lqg_t_on + settle_t, orders = [large, small] with \
     large >= small >= 1, segment >= 16, forcing_floor >= 0, fit_st_band = [lo, hi] with \
     0 < lo < hi, fit_st_resolution > 0, 0 < fit_min_coherence <= 1, \
     observer_orders >= 1, forcing_extra = [[lo, hi, ratio], ...] with 0 <= lo < hi and \
     ratio > 0, refine_t > refine_skip and refine_t > lin_t, refine_forcing \
     \"bands\" or \"snr\" (\"snr\" needs forcing_band), refine_shape_range_db >= 0, \
     refine_forcing_std > 0, robust_gains a non-empty list of positive numbers, \
     robust_orders from 1 to orders[0], robust_gamma_factor > 1, band_st = [lo, hi] \
     with 0 < lo < hi";

impl Settings {
    /// The `[reproduce]` table (absent: the defaults), typed and checked;
    /// errors name `origin` and the key. `cavity check` calls this too.
    pub fn from_table(table: Option<toml::Value>, origin: &str) -> Result<Settings> {
        let s: Settings = match table {
            Some(v) => v.try_into().map_err(|e: toml::de::Error| {
                let e = e.to_string().trim().replace('\n', " ");
                anyhow!("{origin}: [reproduce]: {e}")
            })?,
            None => Settings::default(),
        };
        let bad: Vec<&str> = s
            .bad_run_keys()
            .into_iter()
            .chain(s.bad_model_keys())
            .collect();
        if !bad.is_empty() {
            bail!(
                "{origin}: [reproduce]: bad value of {} ({EXPECTED})",
                bad.join(", ")
            );
        }
        if s.stabilizer == Stabilizer::DynamicPhasor && s.phasor_modes.is_empty() {
            bail!(
                "{origin}: [reproduce]: phasor_modes is empty; give the dynamic phasor's modes \
                 ([{{ freq, gain, phase_deg }}]) or stabilizer = \"none\""
            );
        }
        super::stages::envelope_check(&s, origin)?;
        Ok(s)
    }

    /// The keys of the DNS runs (times, forcing, loop) out of range.
    fn bad_run_keys(&self) -> Vec<&'static str> {
        let s = self;
        [
            ("jobs", s.jobs == 0),
            ("open_t", !positive(s.open_t)),
            (
                "open_record_t",
                s.open_record_t
                    .is_some_and(|t| !(t.is_finite() && t >= s.open_t)),
            ),
            ("noise_var", !positive(s.noise_var)),
            ("forcing_std", !positive(s.forcing_std)),
            ("lin_t", !positive(s.lin_t)),
            ("id_t", !positive(s.id_t - s.lin_t)),
            ("closed_t", !positive(s.closed_t - s.lqg_t_on - s.settle_t)),
            (
                "forcing_floor",
                !(s.forcing_floor.is_finite() && s.forcing_floor >= 0.0),
            ),
            (
                "forcing_extra",
                s.forcing_extra
                    .iter()
                    .any(|&[lo, hi, r]| !(lo >= 0.0 && hi > lo && positive(r))),
            ),
            (
                "refine_t",
                s.refine && !(positive(s.refine_t - s.refine_skip) && s.refine_t > s.lin_t),
            ),
            (
                "refine_forcing",
                s.refine_forcing == RefineForcing::Snr && s.forcing_band.is_none(),
            ),
            (
                "refine_shape_range_db",
                !(s.refine_shape_range_db.is_finite() && s.refine_shape_range_db >= 0.0),
            ),
            (
                "refine_forcing_std",
                s.refine_forcing_std.is_some_and(|v| !positive(v)),
            ),
        ]
        .into_iter()
        .filter_map(|(k, bad)| bad.then_some(k))
        .collect()
    }

    /// The keys of the models, spectra and designs out of range.
    fn bad_model_keys(&self) -> Vec<&'static str> {
        let s = self;
        let band = |b: [f64; 2]| !(positive(b[0]) && b[1] > b[0]);
        [
            ("orders", s.orders[1] == 0 || s.orders[0] < s.orders[1]),
            ("segment", s.segment < 16),
            ("fit_st_band", band(s.fit_st_band)),
            ("fit_st_resolution", !positive(s.fit_st_resolution)),
            (
                "fit_min_coherence",
                !(s.fit_min_coherence > 0.0 && s.fit_min_coherence <= 1.0),
            ),
            ("observer_orders", s.observer_orders.contains(&0)),
            (
                "robust_gains",
                s.robust
                    && (s.robust_gains.is_empty() || s.robust_gains.iter().any(|&g| !positive(g))),
            ),
            (
                "robust_orders",
                s.robust_orders.iter().any(|&o| o == 0 || o > s.orders[0]),
            ),
            ("band_st", band(s.band_st)),
            (
                "robust_gamma_factor",
                !(s.robust_gamma_factor.is_finite() && s.robust_gamma_factor > 1.0),
            ),
        ]
        .into_iter()
        .filter_map(|(k, bad)| bad.then_some(k))
        .collect()
    }
}
