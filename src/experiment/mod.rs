//! `empower experiment`: pre-train → fine-tune sweeps, results as CSV and
//! learning curves (SPEC §1.3, §1.5).

pub mod compare;
pub mod config;
pub mod deviations;
pub mod floor;
pub mod results;
pub mod run;

pub use config::{Algorithm, ConfigError, Empowerment, ExperimentConfig, Goals, Pretrain, Variant};
pub use deviations::deviations;
pub use results::{EvalRow, Summary};
pub use run::{plan, run_experiment, Shard};
