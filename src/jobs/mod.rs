//! The commands as library functions: the only code that decides file names, writes outputs
//! beside their inputs, and turns errors into messages for the terminal.

pub mod batch;
pub mod calibrate;
pub mod compare;
pub mod overlay;
pub mod process;
pub mod simulate;
