//! Finite-element numerics for the deck model (pure numerics): banded
//! symmetric matrices and their LDL^T ([`band`]), the lowest eigenpairs of
//! K phi = lambda M phi by shift-invert Lanczos with mass-normalised shapes
//! ([`eigen`]), the 3D Timoshenko beam element ([`beam`]) and the
//! orthotropic deck panel element ([`plate`]).

pub mod band;
pub mod beam;
pub mod eigen;
pub mod plate;

/// What can go wrong building or solving the model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeError {
    #[error("structure description: {0}")]
    Spec(String),
    #[error("stiffness matrix singular at equation {equation} (pivot {pivot:e}): a mechanism or a free part")]
    Singular { equation: usize, pivot: f64 },
    #[error("eigen solver: {0}")]
    Eigen(String),
}
