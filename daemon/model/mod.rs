//! Pure footbridge/walker physics: modal deck model, walker load models
//! (moving force, MSDA, MSD + external force), the closed-form transfer
//! functions of the paper (eqs. 7-12, 14) and a fast time integrator.
//!
//! Sign convention used throughout the module: deck displacements,
//! velocities, accelerations and "deck forces" are positive **up**. Walking
//! loads (`F` of eq. 5, the external force of eq. 14) are positive **down**
//! on the deck, as a ground-reaction fluctuation pushes the deck down. The
//! actuator force `F_a` (eq. 11) is positive when it pushes the body up and
//! the deck down. With these conventions the simulated upward deck force over
//! `F_a` on a rigid deck is exactly `G_H` of eq. (10) and the simulated
//! midspan acceleration over `F_a` is exactly `GH_CL` of eq. (7).
//!
//! Static weights are not modelled (eq. 5 "disregarding the static load
//! term"): all outputs are dynamic parts about the static equilibrium.

pub mod crowd;
pub mod modal;
pub mod naive;
pub mod sim;
pub mod transfer;
pub mod walker;

pub use modal::{ModalModel, Mode, ShapeKind};
pub use sim::{predict, Prediction, SensorPoint, SimConfig, Simulator};
pub use transfer::Complex;
pub use walker::{
    iso10137_dlf, ActuatorWeight, Body, Direction, Harmonics, Path, StepFrequency, WalkerModel,
};

/// Gravitational acceleration used to turn masses into weights (m/s^2).
pub const GRAVITY: f64 = 9.81;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("invalid parameter {name} = {value}")]
    InvalidParameter { name: &'static str, value: f64 },
    #[error("step frequency {0} Hz is outside ISO 10137 table 7 (1.2-2.4 Hz)")]
    IsoRangeExceeded(f64),
    #[error("{0} modes given; the integrator supports at most {max}", max = sim::MAX_MODES)]
    TooManyModes(usize),
    #[error("simulation would need {0} output samples; refusing")]
    TooLong(f64),
}

/// Checks a finite parameter against a lower bound (strict or not).
pub(crate) fn check(
    name: &'static str,
    value: f64,
    min: f64,
    strict: bool,
) -> Result<(), ModelError> {
    let ok = value.is_finite() && if strict { value > min } else { value >= min };
    if ok {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter { name, value })
    }
}
