//! `cavity._cavity`: the compiled half of the Python package `cavity`.
//! Each function takes float64 C-ordered arrays (the Python half in
//! `python/cavity/` converts and checks what users pass, and writes the
//! docstrings) and returns dicts of numpy arrays and numbers. Every
//! computation runs with the GIL released.

mod convert;
mod design;
mod files;
mod ident;
mod spectra;

use pyo3::prelude::*;

#[pymodule]
fn _cavity(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // As the binary does (src/main.rs): faer's dense work split in two
    // whatever the rayon pool's size, so that results here are the CLI's
    // to the last bit.
    faer::set_global_parallelism(faer::Par::rayon(2));
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<files::PyControllerFile>()?;
    m.add_function(wrap_pyfunction!(ident::okid, m)?)?;
    m.add_function(wrap_pyfunction!(ident::ocid, m)?)?;
    m.add_function(wrap_pyfunction!(ident::era, m)?)?;
    m.add_function(wrap_pyfunction!(ident::identify, m)?)?;
    m.add_function(wrap_pyfunction!(ident::predictive_fit, m)?)?;
    m.add_function(wrap_pyfunction!(design::dare, m)?)?;
    m.add_function(wrap_pyfunction!(design::lqg, m)?)?;
    m.add_function(wrap_pyfunction!(design::loop_shaping, m)?)?;
    m.add_function(wrap_pyfunction!(design::margins, m)?)?;
    m.add_function(wrap_pyfunction!(design::nugap, m)?)?;
    m.add_function(wrap_pyfunction!(design::stability_margin, m)?)?;
    m.add_function(wrap_pyfunction!(spectra::welch, m)?)?;
    m.add_function(wrap_pyfunction!(spectra::coherence, m)?)?;
    m.add_function(wrap_pyfunction!(spectra::tfestimate, m)?)?;
    m.add_function(wrap_pyfunction!(files::read_record, m)?)?;
    m.add_function(wrap_pyfunction!(files::write_record, m)?)?;
    m.add_function(wrap_pyfunction!(files::read_model, m)?)?;
    m.add_function(wrap_pyfunction!(files::write_model, m)?)?;
    m.add_function(wrap_pyfunction!(files::read_controller, m)?)?;
    m.add_function(wrap_pyfunction!(files::write_controller, m)?)?;
    Ok(())
}
