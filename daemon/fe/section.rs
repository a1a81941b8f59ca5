//! Member sections from the description and the material parameters: the
//! stringers as GFRP profile plus bonded CFRP strips (one transformed
//! section), the crossbeams, and the concrete end blocks.

use super::beam::BeamSection;
use super::params::{FeParams, ParamId};
use super::spec::{EndBlockSpec, PostSpec, ProfileSpec, StringerSpec};

const MM: f64 = 1e-3;
const MM2: f64 = 1e-6;
const MM4: f64 = 1e-12;

/// A GFRP profile with its own moduli (E_1, G_12) and the strips' (CFRP
/// E_1-C, rho_CFRP). The strips sit on the outer faces of both flanges, so
/// the section stays symmetric about its major axis and the centroid does
/// not move; they add A d^2 to the major-axis inertia and are taken as
/// carrying no shear (the web does).
pub fn profile_section(
    profile: &ProfileSpec,
    strips: Option<&super::spec::StripSpec>,
    e1: f64,
    g12: f64,
    p: &FeParams,
) -> BeamSection {
    let rho = p.get(ParamId::RhoGfrp);
    let a = profile.area_mm2 * MM2;
    let iy = profile.iy_mm4 * MM4;
    let iz = profile.iz_mm4() * MM4;
    let (mut ea, mut ei_v, mut ei_l) = (e1 * a, e1 * iy, e1 * iz);
    let (mut mass, mut rot_v, mut rot_l) = (rho * a, rho * iy, rho * iz);
    if let Some(s) = strips {
        let (ec, rc) = (p.get(ParamId::E1C), p.get(ParamId::RhoCfrp));
        let (w, t) = (s.width_mm * MM, s.thickness_mm * MM);
        let d = 0.5 * profile.h_mm * MM + 0.5 * t;
        let ac = 2.0 * w * t;
        let ic_v = 2.0 * (w * t.powi(3) / 12.0 + w * t * d * d);
        let ic_l = 2.0 * t * w.powi(3) / 12.0;
        ea += ec * ac;
        ei_v += ec * ic_v;
        ei_l += ec * ic_l;
        mass += rc * ac;
        rot_v += rc * ic_v;
        rot_l += rc * ic_l;
    }
    BeamSection {
        ea,
        gj: g12 * profile.torsion_mm4() * MM4,
        ei_z_defl: ei_v,
        ei_y_defl: ei_l,
        gas_z_defl: g12 * profile.shear_area_mm2() * MM2,
        gas_y_defl: g12 * profile.lateral_shear_area_mm2() * MM2,
        mass,
        rot_z_defl: rot_v,
        rot_y_defl: rot_l,
        polar: rot_v + rot_l,
    }
}

pub fn stringer_section(s: &StringerSpec, p: &FeParams) -> BeamSection {
    profile_section(
        &s.profile,
        s.strips.as_ref(),
        p.get(ParamId::E1St),
        p.get(ParamId::G12St),
        p,
    )
}

pub fn crossbeam_section(profile: &ProfileSpec, p: &FeParams) -> BeamSection {
    profile_section(
        profile,
        None,
        p.get(ParamId::E1Cr),
        p.get(ParamId::G12Cr),
        p,
    )
}

/// A concrete block as a beam across the deck: section `length_m` (along
/// the span) by `height_m`; `mass_factor` spreads the mass of a block wider
/// than the stringer lines it spans over them.
pub fn block_section(b: &EndBlockSpec, mass_factor: f64, p: &FeParams) -> BeamSection {
    let (e, rho) = (p.get(ParamId::EC), p.get(ParamId::RhoC));
    let g = e / (2.0 * (1.0 + b.poisson));
    let (bx, h) = (b.length_m, b.height_m);
    let a = bx * h;
    let i_v = bx * h.powi(3) / 12.0;
    let i_l = h * bx.powi(3) / 12.0;
    // Saint-Venant constant of a rectangle (Roark): long side p, short q.
    let (pl, q) = if bx >= h { (bx, h) } else { (h, bx) };
    let j = pl * q.powi(3) * (1.0 / 3.0 - 0.21 * q / pl * (1.0 - q.powi(4) / (12.0 * pl.powi(4))));
    BeamSection {
        ea: e * a,
        gj: g * j,
        ei_z_defl: e * i_v,
        ei_y_defl: e * i_l,
        gas_z_defl: 5.0 / 6.0 * g * a,
        gas_y_defl: 5.0 / 6.0 * g * a,
        mass: mass_factor * rho * a,
        rot_z_defl: mass_factor * rho * i_v,
        rot_y_defl: mass_factor * rho * i_l,
        polar: mass_factor * rho * (i_v + i_l),
    }
}

/// A handrail post as a rigid body: mass and principal moments about its
/// own centre (a slender vertical bar: m l^2 / 12 about the horizontal
/// axes). Its cantilever frequency (about 40 Hz for the SHS 60x60x5) is
/// far above the modes updated, so it moves with the stringer it is bolted
/// to.
pub fn post_body(s: &PostSpec, p: &FeParams) -> (f64, [f64; 3]) {
    let rho = p.get(ParamId::RhoGfrp);
    let a = s.profile.area_mm2 * MM2;
    let m = rho * a * s.length_m + s.extra_mass_kg;
    let jh = m * s.length_m.powi(2) / 12.0;
    let jv = rho * 2.0 * s.profile.iy_mm4 * MM4 * s.length_m;
    (m, [jh, jh, jv])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fe::spec::StructureSpec;

    #[test]
    fn stringer_sections_of_appendix_a_with_strips() {
        let s = StructureSpec::reference();
        let p = FeParams::nominal();
        let centre = stringer_section(&s.stringers[1], &p);
        // I 300x150x15 with two 150 x 4.9 strips at 152.45 mm: 24 GPa x
        // 119e6 mm^4 + 139 GPa x 2 (150 x 4.9^3 / 12 + 735 x 152.45^2) mm^4.
        let expect = 24e9 * 119e-6
            + 139e9 * 2.0 * (150.0 * 4.9f64.powi(3) / 12.0 + 735.0 * 152.45f64.powi(2)) * 1e-12;
        assert!((centre.ei_z_defl / expect - 1.0).abs() < 1e-12);
        // 15.7 kg/m of GFRP + 2.28 kg/m of CFRP.
        assert!((centre.mass - (1800.0 * 8740e-6 + 1550.0 * 1470e-6)).abs() < 1e-9);
        assert!((centre.gas_z_defl - 3e9 * 4280e-6).abs() < 1e-3);
        // The strips roughly double the stringers' bending stiffness: the
        // CFRP carries 62 % of it.
        let bare = 24e9 * 119e-6;
        assert!(centre.ei_z_defl > 2.5 * bare && centre.ei_z_defl < 2.8 * bare);
    }
}
