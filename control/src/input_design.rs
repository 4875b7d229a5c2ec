//! Input design for closed-loop identification: the forcing spectrum under
//! which the output and the input clear the measurement noise by the same
//! margin at every frequency.
//!
//! In the loop u = uw - K y_m, y_m = G u + n (n the sensor noise, PSD N),
//! an estimate from the exogenous forcing uw sees the coherences
//!
//! ```text
//! uw with y_m:  |G|^2 S_uw / (|G|^2 S_uw + N)
//! uw with u:    S_uw / (S_uw + |K|^2 N)
//! ```
//!
//! (u = S (uw - K n) and y_m = G S uw + S n with S = 1 / (1 + G K): the
//! sensitivity cancels). So both reach one signal-to-noise ratio r at once
//! where S_uw = r N max(1 / |G|^2, |K|^2): the forcing must be strong where
//! the plant is weak, so that its response clears the noise, and where the
//! controller is strong, so that the forcing outweighs the noise the
//! controller feeds back into u. White forcing instead spends its variance
//! where the response is already well above the noise. Disturbances of the
//! flow itself add to N where the plant resonates, which this design leaves
//! out: there the coherence it predicts is an upper bound.

use crate::error::{ControlError, Result};

/// The relative forcing PSD max(1 / |G|^2, |K|^2) at each frequency, clipped
/// to at most `range_db` above its smallest value (the frequencies where the
/// plant's gain is tiny would otherwise take all the variance), scaled to a
/// largest value of 1. `g_mag`, `k_mag`: |G| and |K| at the same
/// frequencies (K: 0 for an open loop).
pub fn snr_psd_shape(g_mag: &[f64], k_mag: &[f64], range_db: f64) -> Result<Vec<f64>> {
    if g_mag.len() != k_mag.len() || g_mag.is_empty() {
        return Err(ControlError::invalid(format!(
            "input design: {} plant gains and {} controller gains; they must be equally \
             many, at least one",
            g_mag.len(),
            k_mag.len()
        )));
    }
    if !(range_db.is_finite() && range_db >= 0.0) {
        return Err(ControlError::invalid(format!(
            "input design: range = {range_db} dB; it must be finite and >= 0"
        )));
    }
    if let Some(g) = g_mag.iter().find(|g| !(g.is_finite() && **g > 0.0)) {
        return Err(ControlError::invalid(format!(
            "input design: plant gain {g}; every |G| must be positive and finite"
        )));
    }
    if let Some(k) = k_mag.iter().find(|k| !(k.is_finite() && **k >= 0.0)) {
        return Err(ControlError::invalid(format!(
            "input design: controller gain {k}; every |K| must be finite and >= 0"
        )));
    }
    let need: Vec<f64> = g_mag
        .iter()
        .zip(k_mag)
        .map(|(g, k)| (1.0 / (g * g)).max(k * k))
        .collect();
    let lo = need.iter().cloned().fold(f64::INFINITY, f64::min);
    let cap = lo * 10f64.powf(range_db / 10.0);
    let clipped: Vec<f64> = need.iter().map(|v| v.min(cap)).collect();
    let top = clipped.iter().cloned().fold(0.0, f64::max);
    Ok(clipped.iter().map(|v| v / top).collect())
}

/// The coherences of uw with y_m and with u that a forcing PSD `s_uw` gives
/// against sensor noise of PSD `noise` alone (see the module text), at each
/// frequency of `g_mag` and `k_mag`.
pub fn predicted_coherence(
    g_mag: &[f64],
    k_mag: &[f64],
    s_uw: &[f64],
    noise: f64,
) -> Vec<(f64, f64)> {
    g_mag
        .iter()
        .zip(k_mag)
        .zip(s_uw)
        .map(|((g, k), s)| {
            let y = g * g * s / (g * g * s + noise);
            let u = s / (s + k * k * noise);
            (y, u)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::StateSpace;
    use crate::signals::{shaped_noise, white_noise};
    use crate::spectral::{WelchOptions, coherence};
    use ndarray::{Array1, array};

    #[test]
    fn shape_is_the_larger_need_clipped_and_scaled() {
        let g = [0.1, 1.0, 10.0, 0.001];
        let k = [0.0, 5.0, 0.0, 0.0];
        // Needs 100, 25, 0.01, 1e6; clipped 20 dB above 0.01 (at 1), over 1.
        let s = snr_psd_shape(&g, &k, 20.0).unwrap();
        let near = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(near(&s, &[1.0, 1.0, 0.01, 1.0]), "{s:?}");
        let s = snr_psd_shape(&g, &k, 40.0).unwrap();
        assert!(near(&s, &[1.0, 0.25, 1e-4, 1.0]), "{s:?}");
        assert!(snr_psd_shape(&g, &k[..2], 10.0).is_err());
        assert!(snr_psd_shape(&[0.0], &[1.0], 10.0).is_err());
        assert!(snr_psd_shape(&[1.0], &[1.0], -1.0).is_err());
    }

    /// A resonant plant in a loop of a static gain with sensor noise: the
    /// designed forcing brings the coherences the module predicts (measured
    /// on the simulated loop), and beats white forcing of the same variance
    /// at its worst frequencies.
    #[test]
    fn designed_forcing_evens_the_coherence_of_a_simulated_loop() {
        let dt = 1.0;
        // Poles at radius 0.97, 0.1 cycles per sample: |G| spans ~40 dB over 0.02-0.4.
        let (r, w) = (0.97f64, 2.0 * std::f64::consts::PI * 0.1);
        let g = StateSpace::new(
            array![[2.0 * r * w.cos(), -r * r], [1.0, 0.0]],
            array![[1.0], [0.0]],
            array![[0.05, 0.0]],
            array![[0.0]],
            dt,
        )
        .unwrap();
        let kgain = 2.0;
        let noise_var: f64 = 1e-5;
        let n = 1 << 16;
        let freqs: Vec<f64> = (0..=200).map(|i| 0.02 + 0.38 * i as f64 / 200.0).collect();
        let gm: Vec<f64> = g
            .freqresp(&freqs)
            .unwrap()
            .iter()
            .map(|m| m[[0, 0]].norm())
            .collect();
        let km = vec![kgain; freqs.len()];
        let shape = snr_psd_shape(&gm, &km, 30.0).unwrap();
        let table: Vec<(f64, f64)> = freqs
            .iter()
            .zip(&shape)
            .map(|(f, s)| (*f, s.sqrt()))
            .collect();
        let std = 0.3;
        let simulate = |uw: &[f64]| {
            let nz = white_noise(n, noise_var.sqrt(), None, dt, 77);
            let mut x = Array1::<f64>::zeros(2);
            let (mut ys, mut us) = (Vec::with_capacity(n), Vec::with_capacity(n));
            for k in 0..n {
                let ym = g.c.dot(&x)[0] + nz[k];
                let u = uw[k] - kgain * ym;
                x = g.a.dot(&x) + &(&g.b.column(0) * u);
                ys.push(ym);
                us.push(u);
            }
            (ys, us)
        };
        let opt = WelchOptions {
            segment_len: 512,
            ..WelchOptions::default()
        };
        let worst = |uw: &[f64]| {
            let (y, u) = simulate(uw);
            let cy = coherence(uw, &y, dt, &opt).unwrap();
            let cu = coherence(uw, &u, dt, &opt).unwrap();
            let mut worst: f64 = 1.0;
            for (i, f) in cy.freq.iter().enumerate() {
                if (0.03..0.39).contains(f) {
                    worst = worst.min(cy.value[i].min(cu.value[i]));
                }
            }
            worst
        };
        let designed = shaped_noise(n, std, &table, dt, 5);
        let white = white_noise(n, std, Some((0.02, 0.4)), dt, 5);
        let (wd, ww) = (worst(&designed), worst(&white));
        // Predicted for the designed forcing: S_uw = std^2 shape / integral.
        let integral: f64 = shape.iter().sum::<f64>() * (freqs[1] - freqs[0]);
        let s_uw: Vec<f64> = shape.iter().map(|s| std * std * s / integral).collect();
        let pred = predicted_coherence(&gm, &km, &s_uw, 2.0 * noise_var * dt);
        let pred_worst = pred.iter().map(|(a, b)| a.min(*b)).fold(1.0, f64::min);
        // Measured 2026-12-22: the worst coherence over the band 0.857 with
        // the design (predicted 0.916: the estimate's scatter over 255
        // segments, at the resonance), 0.760 with white forcing. At 10
        // times the noise: 0.436 designed, 0.237 white.
        assert!(wd > ww + 0.05, "designed {wd} white {ww}");
        assert!(
            (wd - pred_worst).abs() < 0.1,
            "designed {wd} predicted {pred_worst}"
        );
    }
}
