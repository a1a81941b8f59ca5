//! Finite-element model of the deck (pure numerics): built from the
//! structure description of the configuration, analysed for its lowest
//! modes and for the static test's sag.
//!
//! Model (see [`mesh`] for the geometry): a plate-and-beam model. The three
//! stringers are 3D Timoshenko beams on their centroidal axes, each a GFRP
//! profile (Appendix A) with its bonded CFRP strips in one transformed
//! section (the strips carry 62 % of the bending stiffness, so they are not
//! a detail); the crossbeams are Timoshenko beams across between the
//! stringer axes; the deck panels are orthotropic plates (membrane QM6 +
//! Kirchhoff ACM bending) in their own mid-plane with the strong
//! (pultrusion) direction across the span; the clamps join panel and top
//! flanges as steel dowels (slip stiffness from E_s) through rigid links;
//! the concrete end blocks are stiff beams across the support lines,
//! carrying their 324 kg and their rotary inertia; the handrail posts are
//! rigid bodies on the outer stringers; the non-structural mass is spread
//! on the panels. Bearings under the blocks: pinned at x = 0, roller at
//! x = L.
//!
//! Shear: pultruded GFRP has G_12 / E_1 = 1/8 (steel 0.38), so shear
//! deformation of the stringers is 2-3 % of the first frequency (it grows
//! with the mode number) and is kept: interdependent Timoshenko elements
//! ([`beam`]) with the web area A_w of Appendix A. The panels are thin for
//! their 0.75 m span between stringers and are Kirchhoff plates.
//!
//! The static test (sec. 3.1): the sag is computed under gravity on the
//! whole model plus the 0.70 kN/m^2 on the deck ([`Analysis`] also gives
//! the two parts). A simply supported beam has
//! f_1^2 delta = 5 pi^2 / 1536 (g + q/m) whatever its stiffness; with
//! q = 0.70 kN/m^2 x 1.5 m = 1.05 kN/m and m = 80 kg/m that is 737 mm Hz^2
//! for load plus self weight against 422 for the load alone. The paper's
//! initial FE (7.25 Hz, 13.9 mm) gives 731 and the test (7.66 Hz, 12.8 mm)
//! 751: both are sags under self weight plus load (the load alone would be
//! 8.0 and 7.2 mm). A dial zeroed on the finished bridge cannot see its self
//! weight, so either the paper's test was zeroed before the deck took its
//! weight or its static stiffness is far below its dynamic one; the paper
//! does not say, and the figures only fit the first reading.
//!
//! # The reference deck before updating
//!
//! [`StructureSpec::reference`] with table 3's values (807 equations, one
//! analysis about 10 ms in the test profile):
//!
//! | | this model | paper, initial FE | measured |
//! | --- | --- | --- | --- |
//! | mode 1, vertical bending | 7.81 Hz | 7.25 Hz | 7.66 Hz |
//! | mode 2, antisymmetric, torsional-lateral (kinetic energy 56 % vertical, 38 % lateral) | 13.49 Hz | 10.01 Hz | 10.96 Hz |
//! | mode 3, antisymmetric, lateral-torsional (31 % vertical, 65 % lateral) | 20.19 Hz | 14.67 Hz | 15.01 Hz |
//! | midspan sag, self weight + 0.70 kN/m^2 | 11.55 mm (6.48 load + 5.07 self weight) | 13.9 mm | 12.8 mm |
//! | total mass | 1472.8 kg (82.5 kg/m without the 648 kg of end blocks) | | 80 kg/m (abstract) |
//!
//! The mesh is converged for these: twice as fine in both directions moves
//! them by at most 0.8 % (7.81 / 13.47 / 20.03 Hz, 11.54 mm).
//!
//! Mode 1 is 7.7 % above the paper's initial FE and 2.0 % above OMA; the
//! sag 17 % below the paper's and 9.8 % below the test. Modes 2 and 3 have
//! the paper's antisymmetric shapes but are 35 % and 38 % stiffer. Both
//! differences come from the one thing the drawings do not give: how the
//! deck works with the stringers.
//!
//! * Composite action. The deck is a continuous orthotropic membrane (E_2-D
//!   = 8 GPa along the span over the panel's 9.5 mm of solid GFRP) tied to
//!   the top flanges by the clamps, taken as steel dowels fixed in panel and
//!   flange (12 E_s I / l^3, one per 0.5 m per stringer: the spacing is an
//!   assumption, the paper does not give it). That makes the deck a partial
//!   top flange. With the slip stiffness 1000 times smaller (the vertical
//!   tie kept) the bending mode falls to 7.35 Hz (lateral modes of the
//!   loose deck come below it) and the sag rises to 13.16 mm, within 1.4 %
//!   and 5 % of the paper's initial FE, and the bending mode is then the
//!   Timoshenko closed form of the three bare stringers within 1.3 % (a
//!   test): the paper's initial shell model evidently had almost no
//!   composite action.
//! * Diaphragm. The same membrane has an in-plane bending stiffness of about
//!   21 MN m^2, twenty times the stringers' lateral stiffness. In torsion the
//!   outer stringers bend in opposite senses and strain the deck's edges in
//!   its plane, so the diaphragm couples torsion with lateral motion and
//!   stiffens both antisymmetric modes. With the clamp slip ten times softer
//!   the model gives 7.52 / 10.98 / 14.86 Hz and 12.50 mm, mode 2 now 96 %
//!   lateral ("low torsional - high lateral") and mode 3 86 % vertical
//!   ("high torsional - low lateral"), as the paper describes them and close
//!   to what was measured. That variant is not the reference: it is a fit to
//!   the measurements, which is what updating is for, and the connection is
//!   not among table 3's parameters (E_s at its lower limit, 160 GPa, gives
//!   7.79 / 13.41 / 19.27 Hz: the +-20 % it allows is nowhere near a factor
//!   of ten). Physically the
//!   real deck is a weaker diaphragm than a continuous plate: the Plank HD
//!   panels are separate pultrusions bolted edge to edge (sec. 2), so the
//!   along-span membrane crosses a joint at every panel; their cells run
//!   across the bridge, so along-span shear between the skins passes
//!   through the webs in bending; and clamps slip at their hole clearance.
//!   An updating of this model should therefore carry the connection (slip
//!   per metre) as a parameter with a wide range; the paper's seven cannot
//!   bring modes 2 and 3 down. `spanwatch update` does so
//!   ([`FeModel::analyse_with_slip`], `crate::updating::UParam::ClampSlip`):
//!   figures in the README, "FE model updating".
//!
//! The paper's Abaqus shell model is one reference, not the truth: its
//! mode 2 error (8.7 % before, 4.3 % after updating) is the same
//! deck-connection question seen from the other side.
//!
//! Run `cargo test --lib fe::analysis::explore -- --ignored --nocapture`
//! for these figures and the connection variants.
//!
//! Modal analysis: K phi = lambda M phi with banded LDL^T ([`band`]) and
//! shift-invert Lanczos ([`eigen`]), mass-normalised shapes; the static
//! solve reuses the factor of K.

pub mod analysis;
pub mod assemble;
pub mod band;
pub mod beam;
pub mod eigen;
pub mod mesh;
pub mod params;
pub mod plate;
pub mod section;
pub mod spec;

pub use analysis::{Analysis, EnergyShare, FeMode, FeModel, Workspace};
pub use params::{FeParams, ParamId, N_PARAMS};
pub use spec::StructureSpec;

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
