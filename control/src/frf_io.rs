//! Frequency-response files: a lab's measured G(f) (swept or stepped sine,
//! or an H1 estimate) as [`crate::frf::FrfData`] for [`crate::frf::fit`].
//!
//! CSV: lines starting with `#` are comments; the first other line is the
//! header. Column names (case and surrounding spaces ignored):
//! - frequency in Hz: `freq`, `f`, `freq_hz` or `frequency` (one of them);
//! - the response, for each channel either `re` and `im`, or a magnitude
//!   (`mag`: linear, `mag_db`: 20 log10 |G|) and a phase (`phase_deg` or
//!   `phase_rad`); several channels carry `_<i>_<j>` (output i, input j,
//!   from 0: `re_0_0`, `im_1_0`), and together fill a q x m grid;
//! - optionally `coherence`: the magnitude-squared coherence in [0, 1]
//!   (as `mscohere` and `scipy.signal.coherence` give), one per frequency.
//!
//! HDF5: root datasets `freq` (Hz), `re` and `im` (1-D, one channel), and
//! optionally `coherence`.
//!
//! Refused, with the file and the column or line named: an unknown or
//! ambiguous column (`phase` without its unit), a channel without its
//! partner, a value that is not a finite number, frequencies that do not
//! increase strictly, a frequency at or below 0 or at or above the Nyquist
//! frequency 1 / (2 dt) of the model's sampling interval.

use crate::error::{ControlError, Result};
use crate::frf::FrfData;
use crate::h5io::H5Reader;
use ndarray::Array2;
use num_complex::Complex64;
use std::collections::BTreeMap;
use std::path::Path;

/// The largest coherence the weights take: gamma^2 = 1 (a noise-free or a
/// rounded estimate) would give an infinite weight, so it is capped; the
/// most trusted frequency then counts at most 1e4 times one at
/// gamma^2 = 0.5 in the squared residual.
pub const COHERENCE_CAP: f64 = 1.0 - 1e-4;

/// The smallest |G| the weights divide by, relative to the largest |G| of
/// the data (60 dB below the peak): near a zero of G the H1 error model
/// (an error proportional to |G|) no longer holds, and 1 / |G| would let
/// one point dominate the fit.
pub const GAIN_FLOOR: f64 = 1e-3;

/// The coherence factor of a frequency's weight, sqrt(c / (1 - c)) for
/// the magnitude-squared coherence `c` capped at [`COHERENCE_CAP`]: see
/// [`coherence_weights`].
pub fn coherence_weight(c: f64) -> f64 {
    let c = c.min(COHERENCE_CAP);
    (c / (1.0 - c)).sqrt()
}

/// The fit's weights from a coherence per frequency: w_k =
/// sqrt(c_k / (1 - c_k)) / |G_k| (|G_k| the Frobenius norm of the
/// response, at least [`GAIN_FLOOR`] times the largest).
///
/// Why: an H1 estimate averaged over n_d segments has the random error
/// |G| sqrt((1 - c) / (2 n_d c)) (Bendat & Piersol, Random Data, the
/// random error of a frequency-response estimate). [`crate::frf::fit`]
/// multiplies each frequency's residual by its weight, so its squared
/// residual by w_k^2 = c / (1 - c) / |G|^2: the inverse of that variance,
/// the least-squares weight of a maximum-likelihood fit (n_d is common to
/// all frequencies and drops out). Measured on a seeded 6-state system
/// with 1-3% noise (tests/identify_frf.rs): the median magnitude error
/// against the truth is 0.0006 with these weights, 0.0022 unweighted and
/// 0.0022 with sqrt(c / (1 - c)) alone: the 1 / |G| is what matters,
/// because the estimate's error grows with the gain.
pub fn coherence_weights(c: &[f64], response: &[Array2<Complex64>]) -> Vec<f64> {
    let gain = |g: &Array2<Complex64>| g.iter().map(|v| v.norm_sqr()).sum::<f64>().sqrt();
    let peak = response.iter().map(gain).fold(0.0, f64::max);
    let floor = GAIN_FLOOR * peak;
    c.iter()
        .zip(response)
        .map(|(&c, g)| coherence_weight(c) / gain(g).max(floor).max(f64::MIN_POSITIVE))
        .collect()
}

/// What one response column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Part {
    Re,
    Im,
    MagLinear,
    MagDb,
    PhaseDeg,
    PhaseRad,
}

impl Part {
    fn of(base: &str) -> Option<Part> {
        Some(match base {
            "re" => Part::Re,
            "im" => Part::Im,
            "mag" => Part::MagLinear,
            "mag_db" => Part::MagDb,
            "phase_deg" => Part::PhaseDeg,
            "phase_rad" => Part::PhaseRad,
            _ => return None,
        })
    }
}

const FREQ_NAMES: [&str; 4] = ["freq", "f", "freq_hz", "frequency"];

const EXPECTED: &str = "expected freq (or f, freq_hz, frequency: Hz), then re and im, or mag \
     (linear) or mag_db with phase_deg or phase_rad, each with _<i>_<j> for several channels, \
     and optionally coherence";

/// The header's meaning: which column is what.
struct Layout {
    freq: usize,
    coherence: Option<usize>,
    /// (output, input) -> (part, column) of that channel's two columns.
    channels: BTreeMap<(usize, usize), Vec<(Part, usize)>>,
    q: usize,
    m: usize,
}

/// A response column's name split into its part and its channel:
/// `re` is (Re, (0, 0)), `mag_db_1_0` is (MagDb, (1, 0)).
fn response_column(name: &str) -> Option<(Part, (usize, usize))> {
    if let Some(p) = Part::of(name) {
        return Some((p, (0, 0)));
    }
    let mut it = name.rsplitn(3, '_');
    let (j, i, base) = (it.next()?, it.next()?, it.next()?);
    let (i, j) = (i.parse().ok()?, j.parse().ok()?);
    Part::of(base).map(|p| (p, (i, j)))
}

/// Why a column that is not one of the format's is refused, as precisely
/// as its name allows.
fn unknown_column(name: &str) -> String {
    let base = name
        .trim_end_matches(|c: char| c.is_ascii_digit() || c == '_')
        .to_string();
    match base.as_str() {
        "phase" => format!(
            "column '{name}': the phase's unit is not stated; expected phase_deg (degrees) or \
             phase_rad (radians)"
        ),
        "mag_lin" | "magnitude" | "abs" | "gain" => {
            format!("column '{name}': expected mag (linear magnitude) or mag_db (20 log10 |G|)")
        }
        "real" | "imag" => format!("column '{name}': expected re and im"),
        "coh" | "coherence" => format!(
            "column '{name}': expected one column 'coherence' (the magnitude-squared coherence \
             of every channel)"
        ),
        _ => format!("unknown column '{name}': {EXPECTED}"),
    }
}

impl Layout {
    fn parse(path: &Path, names: &[String]) -> Result<Layout> {
        let err = |m: String| ControlError::file(path, m);
        let (mut freq, mut coherence) = (None, None);
        let mut channels: BTreeMap<(usize, usize), Vec<(Part, usize)>> = BTreeMap::new();
        for (k, raw) in names.iter().enumerate() {
            let name = raw.trim().to_ascii_lowercase();
            if FREQ_NAMES.contains(&name.as_str()) {
                if let Some(first) = freq.replace(k) {
                    return Err(err(format!(
                        "two frequency columns, '{}' and '{raw}': expected one",
                        names[first]
                    )));
                }
            } else if name == "coherence" {
                if coherence.replace(k).is_some() {
                    return Err(err("two 'coherence' columns: expected one".into()));
                }
            } else if let Some((part, ch)) = response_column(&name) {
                channels.entry(ch).or_default().push((part, k));
            } else {
                return Err(err(unknown_column(raw.trim())));
            }
        }
        let freq = freq.ok_or_else(|| err(format!("no frequency column: {EXPECTED}")))?;
        if channels.is_empty() {
            return Err(err(format!("no response column: {EXPECTED}")));
        }
        for (&(i, j), cols) in channels.iter_mut() {
            cols.sort();
            check_pair(cols, names).map_err(|m| err(format!("channel ({i}, {j}): {m}")))?;
        }
        let q = 1 + channels.keys().map(|c| c.0).max().unwrap_or(0);
        let m = 1 + channels.keys().map(|c| c.1).max().unwrap_or(0);
        if channels.len() != q * m {
            let missing: Vec<String> = (0..q)
                .flat_map(|i| (0..m).map(move |j| (i, j)))
                .filter(|c| !channels.contains_key(c))
                .map(|(i, j)| format!("_{i}_{j}"))
                .collect();
            return Err(err(format!(
                "the channels do not fill a {q} x {m} grid (outputs and inputs from 0): no \
                 columns for {}",
                missing.join(", ")
            )));
        }
        Ok(Layout {
            freq,
            coherence,
            channels,
            q,
            m,
        })
    }
}

/// One channel's columns (sorted by part) must be re + im, or one
/// magnitude and one phase.
fn check_pair(cols: &[(Part, usize)], names: &[String]) -> std::result::Result<(), String> {
    let parts: Vec<Part> = cols.iter().map(|c| c.0).collect();
    let ok = matches!(
        parts.as_slice(),
        [Part::Re, Part::Im]
            | [
                Part::MagLinear | Part::MagDb,
                Part::PhaseDeg | Part::PhaseRad
            ]
    );
    if ok {
        return Ok(());
    }
    let given: Vec<&str> = cols.iter().map(|c| names[c.1].trim()).collect();
    Err(format!(
        "columns {}: expected exactly re and im, or one magnitude (mag or mag_db) and one phase \
         (phase_deg or phase_rad)",
        given.join(", ")
    ))
}

/// G from a channel's two values, by their parts.
fn complex_of(a: (Part, f64), b: (Part, f64)) -> Complex64 {
    let mag = match a.0 {
        Part::Re => return Complex64::new(a.1, b.1),
        Part::MagDb => 10f64.powf(a.1 / 20.0),
        _ => a.1,
    };
    let phase = if b.0 == Part::PhaseDeg {
        b.1.to_radians()
    } else {
        b.1
    };
    Complex64::from_polar(mag, phase)
}

/// Reads an FRF file (HDF5 by its `.h5` / `.hdf5` extension, CSV
/// otherwise) for a model of sampling interval `dt`.
pub fn read(path: &Path, dt: f64) -> Result<FrfData> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(ControlError::invalid(format!(
            "the model's sampling interval dt = {dt}: expected a positive number"
        )));
    }
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    let (freqs, response, coherence) = match ext.as_deref() {
        Some("h5" | "hdf5") => read_h5(path)?,
        _ => read_csv(path)?,
    };
    check_frequencies(path, &freqs, dt)?;
    let weights = coherence
        .map(|c| weights_of(path, &c, &response))
        .transpose()?;
    Ok(FrfData {
        freqs_hz: freqs,
        response,
        weights,
        dt,
    })
}

type Columns = (Vec<f64>, Vec<Array2<Complex64>>, Option<Vec<f64>>);

fn read_csv(path: &Path) -> Result<Columns> {
    let text =
        std::fs::read_to_string(path).map_err(|e| ControlError::file(path, e.to_string()))?;
    // Excel writes a byte-order mark before the header.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let (_, header) = lines
        .next()
        .ok_or_else(|| ControlError::file(path, format!("empty file: {EXPECTED}")))?;
    let names: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
    let layout = Layout::parse(path, &names)?;
    let (mut freqs, mut response, mut coherence) = (Vec::new(), Vec::new(), Vec::new());
    for (k, line) in lines {
        let row = parse_row(path, k + 1, line, &names)?;
        freqs.push(row[layout.freq]);
        coherence.extend(layout.coherence.map(|c| row[c]));
        let mut g = Array2::zeros((layout.q, layout.m));
        for (&(i, j), cols) in &layout.channels {
            g[[i, j]] = complex_of((cols[0].0, row[cols[0].1]), (cols[1].0, row[cols[1].1]));
        }
        response.push(g);
    }
    if freqs.is_empty() {
        return Err(ControlError::file(path, "no data rows after the header"));
    }
    Ok((freqs, response, layout.coherence.map(|_| coherence)))
}

/// One data line's numbers, every one finite.
fn parse_row(path: &Path, line_no: usize, line: &str, names: &[String]) -> Result<Vec<f64>> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != names.len() {
        return Err(ControlError::file(
            path,
            format!(
                "line {line_no}: {} fields; the header has {} columns",
                fields.len(),
                names.len()
            ),
        ));
    }
    fields
        .iter()
        .zip(names)
        .map(|(s, name)| match s.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(ControlError::file(
                path,
                format!("line {line_no}, column '{name}': '{s}' is not a finite number"),
            )),
        })
        .collect()
}

fn read_h5(path: &Path) -> Result<Columns> {
    let r = H5Reader::open(path)?;
    let freqs = r.vector("freq")?.to_vec();
    let (re, im) = (r.vector("re")?, r.vector("im")?);
    let coherence = if r.has("coherence") {
        Some(r.vector("coherence")?.to_vec())
    } else {
        None
    };
    let n = freqs.len();
    for (name, len) in [
        ("re", re.len()),
        ("im", im.len()),
        ("coherence", coherence.as_ref().map_or(n, Vec::len)),
    ] {
        if len != n {
            return Err(ControlError::file(
                path,
                format!("dataset '{name}' has {len} values; 'freq' has {n}"),
            ));
        }
    }
    if n == 0 {
        return Err(ControlError::file(path, "dataset 'freq' is empty"));
    }
    for (name, v) in [("freq", &freqs), ("re", &re.to_vec()), ("im", &im.to_vec())]
        .into_iter()
        .chain(coherence.as_ref().map(|c| ("coherence", c)))
    {
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            return Err(ControlError::file(
                path,
                format!(
                    "dataset '{name}': value {k} is {}; expected a finite number",
                    v[k]
                ),
            ));
        }
    }
    let response = (0..n)
        .map(|k| Array2::from_elem((1, 1), Complex64::new(re[k], im[k])))
        .collect();
    Ok((freqs, response, coherence))
}

/// Frequencies strictly increasing, in (0, 1 / (2 dt)).
fn check_frequencies(path: &Path, f: &[f64], dt: f64) -> Result<()> {
    let err = |m: String| Err(ControlError::file(path, m));
    let nyquist = 0.5 / dt;
    if f[0] <= 0.0 {
        return err(format!(
            "the first frequency is {} Hz; expected frequencies above 0 (the fit takes no DC \
             point)",
            f[0]
        ));
    }
    if let Some(k) = f.windows(2).position(|w| w[1] <= w[0]) {
        let what = if f[k + 1] == f[k] {
            "appears twice"
        } else {
            "is followed by a lower one"
        };
        return err(format!(
            "frequency {} Hz (data row {}) {what}: expected strictly increasing frequencies",
            f[k],
            k + 1
        ));
    }
    let last = f[f.len() - 1];
    if last >= nyquist {
        let above = f.iter().filter(|&&v| v >= nyquist).count();
        return err(format!(
            "{above} frequencies at or above the Nyquist frequency {nyquist} Hz of dt = {dt} (the \
             highest {last} Hz): expected all below 1 / (2 dt); give a smaller dt, or leave those \
             rows out"
        ));
    }
    Ok(())
}

/// The fit's weights from the coherence column (each in [0, 1]).
fn weights_of(path: &Path, c: &[f64], response: &[Array2<Complex64>]) -> Result<Vec<f64>> {
    if let Some(k) = c.iter().position(|v| !(0.0..=1.0).contains(v)) {
        return Err(ControlError::file(
            path,
            format!(
                "column 'coherence', data row {}: {}; expected the magnitude-squared coherence, \
                 in [0, 1]",
                k + 1,
                c[k]
            ),
        ));
    }
    if c.iter().all(|&v| v == 0.0) {
        return Err(ControlError::file(
            path,
            "column 'coherence' is 0 everywhere: no frequency carries information",
        ));
    }
    Ok(coherence_weights(c, response))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(dir: &tempfile::TempDir, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn err(path: &Path) -> String {
        read(path, 0.01).unwrap_err().to_string()
    }

    #[test]
    fn re_im_and_mag_phase_give_the_same_response() {
        let d = tempfile::tempdir().unwrap();
        let g = Complex64::new(0.3, -1.2);
        let (db, deg) = (20.0 * g.norm().log10(), g.arg().to_degrees());
        let a = file(
            &d,
            "a.csv",
            &format!("\u{feff}# lab\nFreq, re, im\n1,{},{}\n2,1,0\n", g.re, g.im),
        );
        let b = file(
            &d,
            "b.csv",
            &format!("f,mag_db,phase_deg\n1,{db},{deg}\n2,0,0\n"),
        );
        let c = file(
            &d,
            "c.csv",
            &format!(
                "freq_hz,mag,phase_rad,coherence\n1,{},{},0.5\n2,1,0,1\n",
                g.norm(),
                g.arg()
            ),
        );
        let (a, b, c) = (
            read(&a, 0.01).unwrap(),
            read(&b, 0.01).unwrap(),
            read(&c, 0.01).unwrap(),
        );
        for x in [&b, &c] {
            assert!((x.response[0][[0, 0]] - g).norm() < 1e-12);
            assert_eq!(x.freqs_hz, vec![1.0, 2.0]);
        }
        assert_eq!(a.response[0][[0, 0]], g);
        assert!(a.weights.is_none());
        // Coherence 0.5 weighs 1 / |G|; coherence 1 is capped at 1e4 times
        // that in the squared residual (|G| = 1 there).
        let w = c.weights.unwrap();
        assert!((w[0] - 1.0 / g.norm()).abs() < 1e-12, "{w:?}");
        assert!((w[1] - 99.995).abs() < 1e-2, "{w:?}");
    }

    #[test]
    fn channels_fill_a_grid() {
        let d = tempfile::tempdir().unwrap();
        let p = file(&d, "m.csv", "freq,re_0_0,im_0_0,re_1_0,im_1_0\n1,1,2,3,4\n");
        let x = read(&p, 0.01).unwrap();
        assert_eq!(x.response[0].dim(), (2, 1));
        assert_eq!(x.response[0][[1, 0]], Complex64::new(3.0, 4.0));
        let p = file(&d, "g.csv", "freq,re_0_0,im_0_0,re_1_1,im_1_1\n1,1,2,3,4\n");
        assert!(err(&p).contains("no columns for _0_1, _1_0"), "{}", err(&p));
    }

    #[test]
    fn bad_files_are_refused_by_name() {
        let d = tempfile::tempdir().unwrap();
        let cases = [
            (
                "freq,mag,phase\n1,1,0\n",
                "column 'phase': the phase's unit is not stated",
            ),
            (
                "freq,re\n1,1\n",
                "channel (0, 0): columns re: expected exactly re and im",
            ),
            ("freq,re,im,mag_db\n1,1,0,0\n", "columns re, im, mag_db"),
            ("hz,re,im\n1,1,0\n", "unknown column 'hz'"),
            (
                "freq,re,im\n1,1,nan\n",
                "line 2, column 'im': 'nan' is not a finite number",
            ),
            (
                "freq,re,im\n1,1,0\n1,1,0\n",
                "frequency 1 Hz (data row 1) appears twice",
            ),
            ("freq,re,im\n2,1,0\n1,1,0\n", "is followed by a lower one"),
            (
                "freq,re,im\n1,1,0\n50,1,0\n",
                "at or above the Nyquist frequency 50 Hz",
            ),
            ("freq,re,im\n0,1,0\n", "expected frequencies above 0"),
            (
                "freq,re,im,coherence\n1,1,0,1.5\n",
                "column 'coherence', data row 1: 1.5",
            ),
            ("freq,re,im\n", "no data rows"),
        ];
        for (i, (text, want)) in cases.iter().enumerate() {
            let p = file(&d, &format!("bad{i}.csv"), text);
            let e = err(&p);
            assert!(
                e.contains(want) && e.contains(&format!("bad{i}.csv")),
                "{text:?}: {e}"
            );
        }
    }

    #[test]
    fn an_hdf5_file_is_read() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.h5");
        {
            let f = hdf5::File::create(&p).unwrap();
            for (name, v) in [
                ("freq", [1.0, 2.0]),
                ("re", [0.5, 0.25]),
                ("im", [-1.0, 0.0]),
            ] {
                crate::h5io::write_vector(&f, name, &ndarray::Array1::from(v.to_vec())).unwrap();
            }
        }
        let x = read(&p, 0.01).unwrap();
        assert_eq!(x.response[0][[0, 0]], Complex64::new(0.5, -1.0));
        assert!(x.weights.is_none());
    }
}
