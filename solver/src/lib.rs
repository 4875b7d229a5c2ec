//! cavity-solver: finite-difference 2D compressible Navier-Stokes over an open
//! cavity (a cavity block and an upper block joined at the mouth), with a
//! shear-layer body-force actuator and wall pressure probes; plus the other
//! plants the control loop drives.

pub mod bc;
pub mod blasius;
pub mod block;
pub mod case;
pub mod checkpoint;
pub mod derived;
pub mod gas;
pub mod grid;
pub mod ops;
pub mod rhs;
pub mod rijke;
pub mod simd;
pub mod snapshot;
pub mod solver;
pub mod validate;
pub mod viscosity;

#[cfg(test)]
mod dns_tests;
