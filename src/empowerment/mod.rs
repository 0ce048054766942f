//! Empowerment (SPEC §1.2): n-step and discounted, exact where it can be,
//! certified intervals where it cannot.

pub mod blahut_arimoto;
pub mod channel;
pub mod deterministic;
pub mod maps;
pub mod symmetry;

pub use blahut_arimoto::{capacity, BaOptions, BaResult, Channel};
pub use maps::{
    compute, Discount, EmpowermentConfig, EmpowermentError, EmpowermentTable, Interval, PiStar,
};
