//! FE model updating (issue 14 items 2-3, sec. 4.3 of the paper), pure
//! numerics: table 3's distributions ([`dist`]), the measured targets and
//! mode matching by MAC ([`modes`], [`eval`]), the Latin-hypercube Spearman
//! sensitivity analysis ([`sensitivity`]), the updating by J1 of eqs. 2-4
//! ([`update`]), and the physical candidates `diagnose` fits to a
//! structural change ([`localise`]).

pub mod dist;
pub mod eval;
pub mod localise;
pub mod modes;
pub mod sensitivity;
pub mod update;

pub use eval::{Evaluator, Response, Targets};
pub use modes::{mac, match_modes, MeasuredMode};
pub use sensitivity::{
    run_sensitivity, run_sensitivity_with, SensitivityConfig, SensitivityResult,
};
pub use update::{run_update, UParam, UpdateConfig, UpdateResult, Weights};

/// What can go wrong setting up or running an updating.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UpdatingError {
    #[error("FE model: {0}")]
    Fe(#[from] crate::fe::FeError),
    #[error("{0}")]
    Config(String),
    #[error("targets: {0}")]
    Targets(String),
}
