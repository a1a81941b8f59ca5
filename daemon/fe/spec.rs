//! What the deck model is built from: the members, their sections, where
//! they are, the masses, supports and the static test. Plain data with
//! serde, so that a deck file can describe it (`[bridge] deck`,
//! read by `config::deck`); [`StructureSpec::reference`] builds the
//! paper's bridge, the default for a bridge of its span. [`crate::fe::mesh`] turns it
//! into elements. Lengths in m, section data in the units of the
//! manufacturer's tables (mm, mm^2, mm^4), as Appendix A gives them.

use serde::{Deserialize, Serialize};

/// A pultruded profile's section, Appendix A.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileSpec {
    /// `i`, `u` (channel) or `shs` (square hollow).
    pub kind: String,
    pub h_mm: f64,
    pub b_mm: f64,
    /// Web thickness (the wall thickness for `shs`).
    pub tw_mm: f64,
    #[serde(default)]
    pub tf_mm: Option<f64>,
    pub area_mm2: f64,
    /// Shear area for major-axis bending (A_w of Appendix A).
    #[serde(default)]
    pub shear_area_mm2: Option<f64>,
    /// Major-axis second moment.
    pub iy_mm4: f64,
    /// Minor-axis second moment (= iy for `shs`).
    #[serde(default)]
    pub iz_mm4: Option<f64>,
}

impl ProfileSpec {
    pub fn tf_mm(&self) -> f64 {
        self.tf_mm.unwrap_or(self.tw_mm)
    }
    pub fn iz_mm4(&self) -> f64 {
        self.iz_mm4.unwrap_or(self.iy_mm4)
    }

    /// Saint-Venant torsion constant (mm^4): sum of b t^3 / 3 over the
    /// walls of an open section (flanges and web between them); Bredt's
    /// 4 A_m^2 t / perimeter for a closed square.
    pub fn torsion_mm4(&self) -> f64 {
        let (h, b, tw, tf) = (self.h_mm, self.b_mm, self.tw_mm, self.tf_mm());
        match self.kind.as_str() {
            "shs" => {
                // Centre-line side m: A_m = m^2, perimeter 4 m.
                let m = b - tw;
                m * m * m * tw
            }
            _ => (2.0 * b * tf.powi(3) + (h - 2.0 * tf) * tw.powi(3)) / 3.0,
        }
    }

    /// Shear area for minor-axis (lateral) bending: the flanges' 5/6 of
    /// 2 b t_f for open sections, the webs' for a hollow square.
    pub fn lateral_shear_area_mm2(&self) -> f64 {
        match self.kind.as_str() {
            "shs" => self.shear_area_mm2(),
            _ => 5.0 / 6.0 * 2.0 * self.b_mm * self.tf_mm(),
        }
    }

    /// Major-axis shear area: A_w if given, else the web(s) between the
    /// flanges.
    pub fn shear_area_mm2(&self) -> f64 {
        self.shear_area_mm2.unwrap_or_else(|| {
            let web = (self.h_mm - 2.0 * self.tf_mm()) * self.tw_mm;
            if self.kind == "shs" {
                2.0 * web
            } else {
                web
            }
        })
    }
}

/// Bonded CFRP strips on the outer faces of both flanges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StripSpec {
    pub width_mm: f64,
    pub thickness_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StringerSpec {
    pub name: String,
    /// Transverse position of the web (m, 0 = centre line).
    pub y_m: f64,
    pub profile: ProfileSpec,
    #[serde(default)]
    pub strips: Option<StripSpec>,
    /// The member's stiffness relative to its section (every term of its
    /// element stiffness, mass unchanged): 1 intact, below 1 a damaged or
    /// debonded member. A physical candidate of `diagnose`
    /// (`crate::updating::localise`), not one of table 3's parameters.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub stiffness_factor: f64,
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CrossbeamSpec {
    pub profile: ProfileSpec,
    /// Positions along the span from the x = 0 support (m).
    pub positions_m: Vec<f64>,
    /// Height of the crossbeam axis above the stringers' centroid (m).
    #[serde(default)]
    pub z_offset_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeckSpec {
    /// Panel weight per area at the nominal GFRP density (Appendix A:
    /// 17.06 kg/m^2); it scales with rho_GFRP.
    pub areal_mass_kg_per_m2: f64,
    /// Panel depth (m).
    pub depth_m: f64,
    /// Thickness of material that carries membrane forces: the panel's
    /// solid GFRP, areal mass / nominal density (m).
    pub membrane_thickness_m: f64,
    /// Equivalent solid thickness in bending (m).
    pub bending_thickness_m: f64,
    /// Pultrusion (strong, E_1) direction across the span (sec. 2).
    #[serde(default = "yes")]
    pub strong_direction_transverse: bool,
}

fn yes() -> bool {
    true
}

/// Handrail posts bolted to the outer face of the outer stringers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PostSpec {
    pub profile: ProfileSpec,
    /// Post length from its bottom end (m).
    pub length_m: f64,
    /// Bottom end below the stringers' centroid (m).
    pub bottom_below_centroid_m: f64,
    /// Post axis outside the outer stringers' web line (m).
    pub outside_web_m: f64,
    /// Extra mass per post (handrail cables, fixings) (kg).
    #[serde(default)]
    pub extra_mass_kg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndBlockSpec {
    /// Along the span (m); centred on the support line.
    pub length_m: f64,
    /// Across (m).
    pub width_m: f64,
    pub height_m: f64,
    /// Poisson's ratio of the concrete (for its shear modulus).
    #[serde(default = "concrete_nu")]
    pub poisson: f64,
}

fn concrete_nu() -> f64 {
    0.2
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupportSpec {
    /// Transverse positions of the bearing areas under each block (m);
    /// each must be on a stringer line.
    pub y_m: Vec<f64>,
    /// Vertical stiffness of each bearing (N/m); `None` = rigid (u_z
    /// eliminated). With a value the bearing's u_z stays an equation and a
    /// spring to the ground carries it. The mesh is built for one or the
    /// other: a model built with a value needs one at every assembly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertical_stiffness_n_per_m: Option<f64>,
}

/// The deck-to-stringer clamps, modelled as steel dowels between the
/// panel and the top flange: shear (slip) stiffness 12 E_s I / l^3 each,
/// smeared over their spacing. Bearing (vertical) and the rotation about
/// the stringer axis are stiff contact: `rigid_factor` times the slip
/// stiffness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConnectionSpec {
    pub clamp_diameter_mm: f64,
    pub clamp_length_mm: f64,
    pub clamp_spacing_m: f64,
    /// Clamps per stringer at each position.
    #[serde(default = "one")]
    pub clamps_per_position: f64,
    #[serde(default = "rigid_factor")]
    pub rigid_factor: f64,
}

fn one() -> f64 {
    1.0
}
fn rigid_factor() -> f64 {
    1000.0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    /// Elements along each crossbeam bay (and the end bays).
    pub elements_per_bay: usize,
    /// Deck elements across between neighbouring stringers.
    pub deck_elements_between_stringers: usize,
    /// Elements along each crossbeam between neighbouring stringers.
    #[serde(default = "one_usize")]
    pub crossbeam_elements: usize,
}

fn one_usize() -> usize {
    1
}

/// The static test of sec. 3.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StaticTestSpec {
    /// Uniform load on the deck (kN/m^2).
    pub pressure_kn_per_m2: f64,
    /// Self-weight included in the computed sag (see `fe` module docs: the
    /// paper's figures are the sag under gravity plus the load).
    pub include_self_weight: bool,
    /// Measured midspan sag (mm): the updating target.
    pub measured_sag_mm: f64,
    /// Where it was measured across (m).
    #[serde(default)]
    pub y_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StructureSpec {
    /// Between the support lines (m).
    pub span_m: f64,
    /// Deck and stringers beyond each support line (m).
    pub overhang_m: f64,
    pub stringers: Vec<StringerSpec>,
    pub crossbeams: CrossbeamSpec,
    pub deck: DeckSpec,
    pub posts: PostSpec,
    pub end_blocks: EndBlockSpec,
    pub supports: SupportSpec,
    pub connection: ConnectionSpec,
    pub mesh: MeshSpec,
    pub static_test: StaticTestSpec,
}

impl StructureSpec {
    /// The reference bridge of the seed paper (sec. 2, Appendix A). Where
    /// the paper is silent the values are assumptions, named as such:
    /// the clamp spacing (0.5 m) and length (40 mm), the post length and
    /// the deck's equivalent bending thickness.
    pub fn reference() -> StructureSpec {
        let i300 = ProfileSpec {
            kind: "i".into(),
            h_mm: 300.0,
            b_mm: 150.0,
            tw_mm: 15.0,
            tf_mm: Some(15.0),
            area_mm2: 8740.0,
            shear_area_mm2: Some(4280.0),
            iy_mm4: 119.0e6,
            iz_mm4: Some(8.54e6),
        };
        let u300 = ProfileSpec {
            kind: "u".into(),
            h_mm: 300.0,
            b_mm: 90.0,
            tw_mm: 15.0,
            tf_mm: Some(15.0),
            area_mm2: 6850.0,
            shear_area_mm2: Some(4050.0),
            iy_mm4: 81.2e6,
            iz_mm4: Some(4.18e6),
        };
        let stringer = |name: &str, y: f64, p: &ProfileSpec, w: f64| StringerSpec {
            name: name.into(),
            y_m: y,
            profile: p.clone(),
            strips: Some(StripSpec {
                width_mm: w,
                thickness_mm: 4.9,
            }),
            stiffness_factor: 1.0,
        };
        StructureSpec {
            span_m: 9.7,
            overhang_m: 0.15,
            stringers: vec![
                stringer("U left", -0.75, &u300, 90.0),
                stringer("I centre", 0.0, &i300, 150.0),
                stringer("U right", 0.75, &u300, 90.0),
            ],
            crossbeams: CrossbeamSpec {
                profile: ProfileSpec {
                    kind: "i".into(),
                    h_mm: 160.0,
                    b_mm: 80.0,
                    tw_mm: 8.0,
                    tf_mm: Some(8.0),
                    area_mm2: 2490.0,
                    shear_area_mm2: Some(1220.0),
                    iy_mm4: 9.66e6,
                    iz_mm4: Some(0.69e6),
                },
                positions_m: (0..7).map(|k| 1.25 + 1.2 * k as f64).collect(),
                z_offset_m: 0.0,
            },
            deck: DeckSpec {
                areal_mass_kg_per_m2: 17.06,
                depth_m: 0.040,
                membrane_thickness_m: 17.06 / 1800.0,
                bending_thickness_m: 0.031,
                strong_direction_transverse: true,
            },
            posts: PostSpec {
                profile: ProfileSpec {
                    kind: "shs".into(),
                    h_mm: 60.0,
                    b_mm: 60.0,
                    tw_mm: 5.0,
                    tf_mm: None,
                    area_mm2: 1110.0,
                    shear_area_mm2: None,
                    iy_mm4: 0.57e6,
                    iz_mm4: None,
                },
                length_m: 1.35,
                bottom_below_centroid_m: 0.15,
                outside_web_m: 0.0375,
                extra_mass_kg: 0.0,
            },
            end_blocks: EndBlockSpec {
                length_m: 0.3,
                width_m: 1.5,
                height_m: 0.3,
                poisson: 0.2,
            },
            supports: SupportSpec {
                y_m: vec![-0.75, 0.75],
                vertical_stiffness_n_per_m: None,
            },
            connection: ConnectionSpec {
                clamp_diameter_mm: 8.0,
                clamp_length_mm: 40.0,
                clamp_spacing_m: 0.5,
                clamps_per_position: 1.0,
                rigid_factor: 1000.0,
            },
            mesh: MeshSpec {
                elements_per_bay: 2,
                deck_elements_between_stringers: 2,
                crossbeam_elements: 1,
            },
            static_test: StaticTestSpec {
                pressure_kn_per_m2: 0.70,
                include_self_weight: true,
                measured_sag_mm: 12.8,
                y_m: 0.0,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_description_round_trips_through_serde_and_refuses_unknown_keys() {
        let r = StructureSpec::reference();
        let json = serde_json::to_string(&r).unwrap();
        let back: StructureSpec = serde_json::from_str(&json).unwrap();
        assert_eq!(back, r);
        let bad = json.replacen("\"span_m\"", "\"spam_m\"", 1);
        assert!(serde_json::from_str::<StructureSpec>(&bad).is_err());
    }
}
