//! One module per subcommand: its arguments and its driver.

pub mod bench;
pub mod check;
pub mod design;
pub mod export;
pub mod identify;
pub mod reproduce;
pub mod run;
pub mod spectrum;
pub mod sweep;
pub mod validate;
