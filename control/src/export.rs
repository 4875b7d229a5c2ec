//! Exports a discrete regulator (y -> uf, plant input u = uw - uf) for a
//! real rig: a self-contained C99 header with a double- and a
//! single-precision step function, or JSON.
//!
//! The C step takes the raw sensor value y and subtracts the operating
//! point itself, e = y - y_offset (the model was fitted to the fluctuations;
//! a DSP fed raw pressures without it applied a constant force), then
//! uf[k] = C x[k] + D e[k]; x[k+1] = A x[k] + B e[k]: the recursion of
//! [`StateSpace::simulate`] on e, as the loop's LTI controller runs it. Doubles are printed with 17
//! significant digits and floats with 9, the fewest that round-trip every
//! value of each type, so the header holds exactly the file's coefficients
//! (and their nearest floats).

use crate::error::{ControlError, Result};
use crate::linalg;
use crate::lti::StateSpace;
use ndarray::Array2;
use num_complex::Complex64;
use serde_json::{Map, Value, json};
use std::fmt::Write;

/// Where the regulator came from and how it was designed.
#[derive(Debug, Clone, Default)]
pub struct ExportInfo {
    /// The controller file the regulator was read from.
    pub source: String,
    /// Design attributes (qu, noise_var, ..., model_file), in order.
    pub attrs: Vec<(String, Value)>,
    /// The operating point subtracted from each measurement before the
    /// regulator sees it (empty: none).
    pub y_offset: Vec<f64>,
    /// The output limit: each uf clipped to [-u_max, u_max] (None: none).
    pub u_max: Option<f64>,
}

impl ExportInfo {
    /// The design attributes of a controller file written by `cavity design`.
    pub fn from_controller_file(cf: &crate::controller_io::ControllerFile, source: &str) -> Self {
        let mut attrs: Vec<(String, Value)> = vec![("method".into(), json!(cf.design.method()))];
        for (name, v) in cf.design.numeric_attrs() {
            attrs.push((name.into(), json!(v)));
        }
        match &cf.design {
            crate::controller_io::DesignRecord::LoopShaping(r) => {
                attrs.push(("weight".into(), json!(r.weight)));
            }
            crate::controller_io::DesignRecord::Lqg { options, .. } => {
                if let Some(w) = &options.qx_output {
                    attrs.push(("qx_output".into(), json!(w)));
                }
            }
        }
        if let Some(a) = cf.design.actuator() {
            attrs.push(("actuator_wn".into(), json!(a.wn)));
            attrs.push(("actuator_zeta".into(), json!(a.zeta)));
            attrs.push(("actuator_k".into(), json!(a.k)));
        }
        attrs.push(("model_file".into(), json!(cf.model_file)));
        // The residuals (numbers) and the extras (text), by name.
        let mut more: std::collections::BTreeMap<String, Value> = cf
            .meta
            .residuals()
            .into_iter()
            .map(|(k, v)| (k.to_string(), json!(v)))
            .collect();
        for (k, v) in &cf.meta.extra {
            more.insert(k.clone(), json!(v));
        }
        attrs.extend(more);
        // ControllerFile::read checked it: finite, one per sensor.
        let y_offset = cf.meta.y_offset.clone().unwrap_or_default();
        ExportInfo {
            source: source.into(),
            attrs,
            y_offset,
            u_max: cf.u_max(),
        }
    }
}

/// How much rounding the coefficients to single precision moves the
/// regulator's poles: the float realization's own dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloatConditioning {
    /// Largest |z| of the double-precision A.
    pub spectral_radius: f64,
    /// Largest |z| of A rounded to f32.
    pub spectral_radius_f32: f64,
    /// Largest distance from a pole of A to the nearest pole of A rounded to f32.
    pub max_pole_shift: f64,
}

impl FloatConditioning {
    /// True if rounding to float turns a stable regulator unstable, or moves
    /// a pole by more than a tenth of the distance of the slowest pole to
    /// the unit circle (the float controller's dynamics would then differ
    /// visibly from the design).
    pub fn is_poor(&self) -> bool {
        let margin = (1.0 - self.spectral_radius).abs();
        (self.spectral_radius < 1.0 && self.spectral_radius_f32 >= 1.0)
            || self.max_pole_shift > 0.1 * margin
    }
}

/// Measures [`FloatConditioning`] of the regulator's A.
pub fn float_conditioning(sys: &StateSpace) -> Result<FloatConditioning> {
    let a32 = sys.a.mapv(|v| v as f32 as f64);
    let p = linalg::eigvals(&sys.a)?;
    let p32 = linalg::eigvals(&a32)?;
    let rho = |v: &[Complex64]| v.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let shift = p
        .iter()
        .map(|z| {
            p32.iter()
                .map(|w| (z - w).norm())
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max);
    Ok(FloatConditioning {
        spectral_radius: rho(&p),
        spectral_radius_f32: rho(&p32),
        max_pole_shift: if p.is_empty() { 0.0 } else { shift },
    })
}

/// A C double literal with 17 significant digits (round-trips exactly).
pub fn c_double(x: f64) -> String {
    format!("{x:.16e}")
}

/// A C float literal with 9 significant digits of `x` rounded to f32
/// (round-trips exactly), with the `f` suffix.
pub fn c_float(x: f64) -> String {
    format!("{:.8e}f", x as f32)
}

/// Checks that `name` is a C identifier (it prefixes every exported symbol).
pub fn check_c_name(name: &str) -> Result<()> {
    let mut ch = name.chars();
    let ok = matches!(ch.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && ch.all(|c| c.is_ascii_alphanumeric() || c == '_');
    if ok {
        Ok(())
    } else {
        Err(ControlError::invalid(format!(
            "name '{name}' is not a C identifier (letters, digits and '_', not starting with a digit)"
        )))
    }
}

fn check_finite(sys: &StateSpace) -> Result<()> {
    for (n, m) in [("A", &sys.a), ("B", &sys.b), ("C", &sys.c), ("D", &sys.d)] {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::invalid(format!(
                "matrix {n} has a non-finite entry; cannot export"
            )));
        }
    }
    if !(sys.dt.is_finite() && sys.dt > 0.0) {
        return Err(ControlError::invalid(format!(
            "dt = {}: it must be positive",
            sys.dt
        )));
    }
    Ok(())
}

/// The float arrays need every coefficient inside the float range.
fn check_float_range(sys: &StateSpace) -> Result<()> {
    for (n, m) in [("A", &sys.a), ("B", &sys.b), ("C", &sys.c), ("D", &sys.d)] {
        if let Some(v) = m.iter().find(|v| v.abs() > f32::MAX as f64) {
            return Err(ControlError::invalid(format!(
                "matrix {n} has the entry {v:e}, beyond the single-precision range; \
                 cannot write the float step function"
            )));
        }
    }
    Ok(())
}

/// One row-major C array; C forbids zero-length arrays, so an empty
/// matrix gets a single unused zero.
fn c_array(out: &mut String, ty: &str, name: &str, m: &Array2<f64>, lit: fn(f64) -> String) {
    let vals: Vec<String> = if m.is_empty() {
        vec![lit(0.0)]
    } else {
        m.iter().map(|&v| lit(v)).collect()
    };
    let _ = writeln!(
        out,
        "/* {name}: {} x {}, row-major */\nstatic const {ty} {name}[{}] = {{",
        m.nrows(),
        m.ncols(),
        vals.len()
    );
    for chunk in vals.chunks(4) {
        let _ = writeln!(out, "    {},", chunk.join(", "));
    }
    out.push_str("};\n");
}

/// Text made safe inside a C block comment: no `*/` (it would end the
/// comment, and gcc would read the rest, a path say, as code) and no line
/// breaks (the next line would lose its ` * `).
fn comment_safe(s: &str) -> String {
    s.replace("*/", "* /").replace(['\n', '\r'], " ")
}

/// The operating point of `info` for a regulator reading `ny` sensors.
fn offsets(info: &ExportInfo, ny: usize) -> Result<Vec<f64>> {
    match info.y_offset.len() {
        0 => Ok(vec![0.0; ny]),
        k if k == ny => Ok(info.y_offset.clone()),
        k => Err(ControlError::invalid(format!(
            "y_offset has {k} value(s) but the regulator reads {ny} sensor(s)"
        ))),
    }
}

/// The self-contained C99 header for the regulator `sys` (y -> uf).
/// Every symbol starts with `name`.
pub fn to_c_header(sys: &StateSpace, info: &ExportInfo, name: &str) -> Result<String> {
    check_c_name(name)?;
    check_finite(sys)?;
    check_float_range(sys)?;
    let y_off = offsets(info, sys.n_inputs())?;
    let cond = float_conditioning(sys)?;
    let up = name.to_ascii_uppercase();
    let mut o = String::new();
    write_header_comment(&mut o, sys, info, name, &y_off, &cond);
    write_constants(&mut o, sys, info.u_max, name, &y_off);
    write_step_functions(&mut o, sys, info.u_max, name);
    let _ = writeln!(o, "#endif /* {up}_H */");
    Ok(o)
}

/// The header's opening comment: source, sign convention, sizes, how to
/// call the step, the single-precision conditioning and the design.
fn write_header_comment(
    o: &mut String,
    sys: &StateSpace,
    info: &ExportInfo,
    name: &str,
    y_off: &[f64],
    cond: &FloatConditioning,
) {
    let (n, ny, nu) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    let _ = writeln!(
        o,
        "/* {name}.h: discrete-time feedback regulator, generated by `cavity export`.\n\
         *\n\
         * Source: {src}\n\
         * Sign convention: the regulator maps the measurement y to the feedback\n\
         *   signal uf; the plant (actuator) input is u = uw - uf, where uw is any\n\
         *   external forcing (zero in pure feedback).\n\
         * Sample period dt = {dt:e} (time units of the model: s for the Rijke\n\
         *   tube, D/c for the cavity); sample rate 1/dt = {fs:e}.\n\
         * Sizes: {n} states, {ny} input(s) y, {nu} output(s) uf.\n\
         * Call {name}_step_d (or _f) once per sample with the raw sensor\n\
         *   value(s) y; the step subtracts the operating point {name}_Y_OFFSET_d/_f\n\
         *   (the model's mean, {offs}) itself:\n\
         *   e = y - Y_OFFSET;  uf[k] = C x[k] + D e[k];  x[k+1] = A x[k] + B e[k].\n\
         * Output limit: {limit}.\n\
         * Call {name}_init_d/_f before the first step and {name}_reset_d/_f to\n\
         *   return to the zero state (e.g. when the loop is re-closed).\n\
         * Coefficients: doubles with 17 significant digits (exactly the file's\n\
         *   values), floats with 9 (the nearest float to each).\n\
         * Single precision: rounding A to float moves its poles by at most\n\
         *   {shift:.3e}; spectral radius {rho:.9} (double), {rho32:.9} (float).",
        src = comment_safe(&info.source),
        limit = match info.u_max {
            Some(u) => format!(
                "each uf clipped to [-{u:e}, {u:e}] ({name}_U_MAX_d/_f; the state\n\
                 *   update does not see the clip: no anti-windup)"
            ),
            None => "none".to_string(),
        },
        offs = y_off
            .iter()
            .map(|v| format!("{v:e}"))
            .collect::<Vec<_>>()
            .join(", "),
        dt = sys.dt,
        fs = 1.0 / sys.dt,
        shift = cond.max_pole_shift,
        rho = cond.spectral_radius,
        rho32 = cond.spectral_radius_f32,
    );
    if cond.is_poor() {
        o.push_str(
            " * WARNING: this realization is poorly conditioned in single precision\n\
             *   (the float poles differ from the design); use the double step.\n",
        );
    }
    if !info.attrs.is_empty() {
        o.push_str(" * Design:\n");
        for (k, v) in &info.attrs {
            let _ = writeln!(
                o,
                " *   {} = {}",
                comment_safe(k),
                comment_safe(&v.to_string())
            );
        }
    }
    o.push_str(" */\n");
}

/// The include guard, the sizes and the sampling, the operating point and
/// the output limit as C constants.
fn write_constants(
    o: &mut String,
    sys: &StateSpace,
    u_max: Option<f64>,
    name: &str,
    y_off: &[f64],
) {
    let (n, ny, nu) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    let up = name.to_ascii_uppercase();
    let _ = write!(
        o,
        "#ifndef {up}_H\n#define {up}_H\n\n\
         #define {up}_N_STATES {n}\n#define {up}_N_INPUTS {ny}\n#define {up}_N_OUTPUTS {nu}\n\
         #define {up}_DT {dt}\n#define {up}_SAMPLE_RATE {fs}\n\n",
        dt = c_double(sys.dt),
        fs = c_double(1.0 / sys.dt),
    );
    let _ = writeln!(
        o,
        "/* The operating point subtracted from y before the regulator sees it. */\n\
         static const double {name}_Y_OFFSET_d[{ny}] = {{{}}};\n\
         static const float {name}_Y_OFFSET_f[{ny}] = {{{}}};",
        y_off
            .iter()
            .map(|&v| c_double(v))
            .collect::<Vec<_>>()
            .join(", "),
        y_off
            .iter()
            .map(|&v| c_float(v))
            .collect::<Vec<_>>()
            .join(", "),
    );
    if let Some(u) = u_max {
        let _ = writeln!(
            o,
            "/* The output limit: each uf is clipped to [-U_MAX, U_MAX]. */\n\
             #define {up}_HAS_U_MAX 1\n\
             static const double {name}_U_MAX_d = {};\n\
             static const float {name}_U_MAX_f = {};",
            c_double(u),
            c_float(u),
        );
    }
}

/// The coefficient arrays, the state type and the reset, init and step
/// functions, in double and in float.
fn write_step_functions(o: &mut String, sys: &StateSpace, u_max: Option<f64>, name: &str) {
    let (n, ny, nu) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    let clip = |suf: &str| match u_max {
        Some(_) => format!(
            "\x20       if (acc > {name}_U_MAX_{suf}) acc = {name}_U_MAX_{suf};\n\
             \x20       else if (acc < -{name}_U_MAX_{suf}) acc = -{name}_U_MAX_{suf};\n"
        ),
        None => String::new(),
    };
    // Zero-size arrays are not C: pad the state to at least one entry.
    let nx = n.max(1);
    for (ty, suf, lit) in [
        ("double", "d", c_double as fn(f64) -> String),
        ("float", "f", c_float as fn(f64) -> String),
    ] {
        for (m, mat) in [("A", &sys.a), ("B", &sys.b), ("C", &sys.c), ("D", &sys.d)] {
            c_array(o, ty, &format!("{name}_{m}_{suf}"), mat, lit);
        }
        let zero = if suf == "d" { "0.0" } else { "0.0f" };
        let clip = clip(suf);
        let _ = write!(
            o,
            "\ntypedef struct {{ {ty} x[{nx}]; }} {name}_state_{suf};\n\n\
             static inline void {name}_reset_{suf}({name}_state_{suf} *s)\n{{\n\
             \x20   int i;\n    for (i = 0; i < {nx}; ++i) s->x[i] = {zero};\n}}\n\n\
             static inline void {name}_init_{suf}({name}_state_{suf} *s)\n{{\n\
             \x20   {name}_reset_{suf}(s);\n}}\n\n\
             /* y: {ny} raw measurement(s) in; uf: {nu} feedback signal(s) out (u = uw - uf). */\n\
             static inline void {name}_step_{suf}({name}_state_{suf} *s, const {ty} *y, {ty} *uf)\n{{\n\
             \x20   {ty} xn[{nx}], e[{ny}];\n    int i, j;\n\
             \x20   for (j = 0; j < {ny}; ++j) e[j] = y[j] - {name}_Y_OFFSET_{suf}[j];\n\
             \x20   for (i = 0; i < {nu}; ++i) {{\n\
             \x20       {ty} acc = {zero};\n\
             \x20       for (j = 0; j < {n}; ++j) acc += {name}_C_{suf}[i * {n} + j] * s->x[j];\n\
             \x20       for (j = 0; j < {ny}; ++j) acc += {name}_D_{suf}[i * {ny} + j] * e[j];\n\
             {clip}\
             \x20       uf[i] = acc;\n    }}\n\
             \x20   for (i = 0; i < {n}; ++i) {{\n\
             \x20       {ty} acc = {zero};\n\
             \x20       for (j = 0; j < {n}; ++j) acc += {name}_A_{suf}[i * {n} + j] * s->x[j];\n\
             \x20       for (j = 0; j < {ny}; ++j) acc += {name}_B_{suf}[i * {ny} + j] * e[j];\n\
             \x20       xn[i] = acc;\n    }}\n\
             \x20   for (i = 0; i < {n}; ++i) s->x[i] = xn[i];\n\
             \x20   (void)xn;\n}}\n\n"
        );
    }
}

fn rows(m: &Array2<f64>) -> Value {
    Value::Array(
        m.rows()
            .into_iter()
            .map(|r| Value::Array(r.iter().map(|&v| json!(v)).collect()))
            .collect(),
    )
}

/// The regulator as JSON: dt, sizes, A, B, C, D (arrays of rows; serde's
/// shortest round-trip floats, so the text holds the exact values) and the design.
pub fn to_json(sys: &StateSpace, info: &ExportInfo) -> Result<Value> {
    check_finite(sys)?;
    let y_off = offsets(info, sys.n_inputs())?;
    let design: Map<String, Value> = info.attrs.iter().cloned().collect();
    Ok(json!({
        "source": info.source,
        "sign_convention": crate::controller_io::SIGN_CONVENTION,
        "step": "e = y - y_offset (y the raw sensor value); uf[k] = C x[k] + D e[k], clipped to [-u_max, u_max] when u_max is not null; x[k+1] = A x[k] + B e[k]",
        "y_offset": y_off,
        "u_max": info.u_max,
        "dt": sys.dt,
        "sample_rate": 1.0 / sys.dt,
        "n_states": sys.n_states(),
        "n_inputs": sys.n_inputs(),
        "n_outputs": sys.n_outputs(),
        "A": rows(&sys.a),
        "B": rows(&sys.b),
        "C": rows(&sys.c),
        "D": rows(&sys.d),
        "design": design,
    }))
}

/// Reads the matrices back from [`to_json`] output.
pub fn from_json(v: &Value) -> Result<StateSpace> {
    let mat = |k: &str| -> Result<Array2<f64>> {
        let bad = || ControlError::invalid(format!("JSON key '{k}': expected an array of rows"));
        let r = v[k].as_array().ok_or_else(bad)?;
        let cols = match (k, r.first()) {
            (_, Some(row)) => row.as_array().ok_or_else(bad)?.len(),
            ("A" | "C", None) => v["n_states"].as_u64().unwrap_or(0) as usize,
            _ => v["n_inputs"].as_u64().unwrap_or(0) as usize,
        };
        let mut m = Array2::zeros((r.len(), cols));
        for (i, row) in r.iter().enumerate() {
            let row = row.as_array().filter(|x| x.len() == cols).ok_or_else(bad)?;
            for (j, x) in row.iter().enumerate() {
                m[[i, j]] = x.as_f64().ok_or_else(bad)?;
            }
        }
        Ok(m)
    };
    let dt = v["dt"]
        .as_f64()
        .ok_or_else(|| ControlError::invalid("JSON key 'dt': expected a number"))?;
    StateSpace::new(mat("A")?, mat("B")?, mat("C")?, mat("D")?, dt)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn literals_round_trip_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut vals = vec![
            0.0,
            -0.0,
            1.0,
            0.1,
            1.0 / 3.0,
            f64::MIN_POSITIVE,
            f64::MAX,
            5e-324,
            -1.2345678901234567e-300,
            f32::MAX as f64,
            f32::MIN_POSITIVE as f64,
        ];
        for _ in 0..10_000 {
            let m: f64 = rng.random_range(-1.0..1.0);
            let e: i32 = rng.random_range(-40..40);
            vals.push(m * 10f64.powi(e));
            vals.push(f64::from_bits(
                rng.random::<u64>() & !(0x7ff << 52) | (0x3ff << 52),
            ));
        }
        for &x in &vals {
            let d = c_double(x);
            assert_eq!(
                d.parse::<f64>().unwrap().to_bits(),
                x.to_bits(),
                "{x} -> {d}"
            );
            if x.abs() > f32::MAX as f64 {
                continue; // to_c_header refuses these (tested below)
            }
            let f = c_float(x);
            let back: f32 = f.strip_suffix('f').unwrap().parse().unwrap();
            assert_eq!(back.to_bits(), (x as f32).to_bits(), "{x} -> {f}");
            // 17 and 9 significant digits: d.dddd...e[+-]x.
            let digits = |s: &str| s.split('e').next().unwrap().replace(['-', '.'], "").len();
            assert_eq!(digits(&d), 17, "{d}");
            assert_eq!(digits(&f), 9, "{f}");
        }
    }

    #[test]
    fn header_and_json_shape() {
        let sys = StateSpace::new(
            array![[0.9, 0.1], [-0.1, 0.8]],
            array![[1.0], [0.5]],
            array![[0.3, -0.2]],
            array![[0.01]],
            0.002,
        )
        .unwrap();
        let info = ExportInfo {
            source: "ctrl.h5".into(),
            attrs: vec![("qu".into(), json!(0.5))],
            y_offset: vec![0.7],
            u_max: None,
        };
        let h = to_c_header(&sys, &info, "rig").unwrap();
        for s in [
            "#ifndef RIG_H",
            "#define RIG_N_STATES 2",
            "static const double rig_A_d[4]",
            "static const float rig_A_f[4]",
            "rig_step_f(rig_state_f *s, const float *y, float *uf)",
            "u = uw - uf",
            "1/dt = 5e2",
            "qu = 0.5",
        ] {
            assert!(h.contains(s), "header lacks {s}:\n{h}");
        }
        assert!(to_c_header(&sys, &info, "9bad").is_err());
        assert!(to_c_header(&sys, &info, "a-b").is_err());
        let mut big = sys.clone();
        big.b[[0, 0]] = 1e39;
        let e = to_c_header(&big, &info, "rig").unwrap_err().to_string();
        assert!(
            e.contains("matrix B") && e.contains("single-precision"),
            "{e}"
        );
        let j = to_json(&sys, &info).unwrap();
        assert_eq!(from_json(&j).unwrap(), sys);
        assert_eq!(j["design"]["qu"], 0.5);
        assert_eq!(j["y_offset"], json!([0.7]));
        assert!(j["u_max"].is_null() && h.contains("Output limit: none."));
        assert!(!h.contains("U_MAX"));
        let limited = ExportInfo {
            u_max: Some(0.25),
            ..info.clone()
        };
        let hl = to_c_header(&sys, &limited, "rig").unwrap();
        for s in [
            "#define RIG_HAS_U_MAX 1",
            "static const double rig_U_MAX_d = 2.5000000000000000e-1;",
            "if (acc > rig_U_MAX_f) acc = rig_U_MAX_f;",
            "each uf clipped to [-2.5e-1, 2.5e-1]",
        ] {
            assert!(hl.contains(s), "header lacks {s}:\n{hl}");
        }
        assert_eq!(to_json(&sys, &limited).unwrap()["u_max"], json!(0.25));
        // Comments stay comments whatever the source path holds.
        let odd = ExportInfo {
            source: "/data/run*/x\n#error".into(),
            ..info.clone()
        };
        let h = to_c_header(&sys, &odd, "rig").unwrap();
        assert!(h.contains("Source: /data/run* /x #error"), "{h}");
        let two = ExportInfo {
            y_offset: vec![0.7, 0.1],
            ..info
        };
        let e = to_c_header(&sys, &two, "rig").unwrap_err().to_string();
        assert!(
            e.contains("y_offset has 2 value(s) but the regulator reads 1"),
            "{e}"
        );
        let c = float_conditioning(&sys).unwrap();
        assert!(!c.is_poor() && c.max_pole_shift < 1e-7, "{c:?}");
    }
}
