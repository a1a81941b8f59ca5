//! The material parameters of table 3, split as the paper's sensitivity
//! analysis splits them (sec. 4.3.1): GFRP density, stringer (St) and
//! crossbeam (Cr) profile moduli, deck (D) moduli, CFRP density and
//! modulus, concrete density and modulus, the steel connectors' modulus
//! and the non-structural mass.
//!
//! Values are kept in SI (Pa, kg/m^3, kg/m^2); [`ParamId::unit_scale`]
//! converts from the table's units (GPa, ...), in which the configuration
//! and the reports speak.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParamId {
    RhoGfrp,
    E1St,
    E2St,
    Nu12St,
    G12St,
    E1Cr,
    E2Cr,
    Nu12Cr,
    G12Cr,
    E1D,
    E2D,
    Nu12D,
    G12D,
    RhoCfrp,
    E1C,
    RhoC,
    EC,
    ES,
    MAdd,
}

pub const N_PARAMS: usize = 19;

impl ParamId {
    pub const ALL: [ParamId; N_PARAMS] = [
        ParamId::RhoGfrp,
        ParamId::E1St,
        ParamId::E2St,
        ParamId::Nu12St,
        ParamId::G12St,
        ParamId::E1Cr,
        ParamId::E2Cr,
        ParamId::Nu12Cr,
        ParamId::G12Cr,
        ParamId::E1D,
        ParamId::E2D,
        ParamId::Nu12D,
        ParamId::G12D,
        ParamId::RhoCfrp,
        ParamId::E1C,
        ParamId::RhoC,
        ParamId::EC,
        ParamId::ES,
        ParamId::MAdd,
    ];

    /// The seven the paper updated (sec. 4.3.1, table 6).
    pub const PAPER_UPDATED: [ParamId; 7] = [
        ParamId::RhoGfrp,
        ParamId::E1St,
        ParamId::G12St,
        ParamId::E2D,
        ParamId::G12D,
        ParamId::E1C,
        ParamId::EC,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// Configuration key (`[structure.parameters]`).
    pub fn key(self) -> &'static str {
        match self {
            ParamId::RhoGfrp => "rho_gfrp",
            ParamId::E1St => "e1_st",
            ParamId::E2St => "e2_st",
            ParamId::Nu12St => "nu12_st",
            ParamId::G12St => "g12_st",
            ParamId::E1Cr => "e1_cr",
            ParamId::E2Cr => "e2_cr",
            ParamId::Nu12Cr => "nu12_cr",
            ParamId::G12Cr => "g12_cr",
            ParamId::E1D => "e1_d",
            ParamId::E2D => "e2_d",
            ParamId::Nu12D => "nu12_d",
            ParamId::G12D => "g12_d",
            ParamId::RhoCfrp => "rho_cfrp",
            ParamId::E1C => "e1_c",
            ParamId::RhoC => "rho_c",
            ParamId::EC => "e_c",
            ParamId::ES => "e_s",
            ParamId::MAdd => "m_add",
        }
    }

    /// The paper's notation (table 3, fig. 8).
    pub fn symbol(self) -> &'static str {
        match self {
            ParamId::RhoGfrp => "rho_GFRP",
            ParamId::E1St => "E_1-St",
            ParamId::E2St => "E_2-St",
            ParamId::Nu12St => "nu_12-St",
            ParamId::G12St => "G_12-St",
            ParamId::E1Cr => "E_1-Cr",
            ParamId::E2Cr => "E_2-Cr",
            ParamId::Nu12Cr => "nu_12-Cr",
            ParamId::G12Cr => "G_12-Cr",
            ParamId::E1D => "E_1-D",
            ParamId::E2D => "E_2-D",
            ParamId::Nu12D => "nu_12-D",
            ParamId::G12D => "G_12-D",
            ParamId::RhoCfrp => "rho_CFRP",
            ParamId::E1C => "E_1-C",
            ParamId::RhoC => "rho_c",
            ParamId::EC => "E_c",
            ParamId::ES => "E_s",
            ParamId::MAdd => "m_add",
        }
    }

    pub fn from_key(key: &str) -> Option<ParamId> {
        ParamId::ALL
            .into_iter()
            .find(|p| p.key() == key || p.symbol().eq_ignore_ascii_case(key))
    }

    /// The unit of table 3 and its factor to SI.
    pub fn unit_scale(self) -> (&'static str, f64) {
        match self {
            ParamId::RhoGfrp | ParamId::RhoCfrp | ParamId::RhoC => ("kg/m^3", 1.0),
            ParamId::Nu12St | ParamId::Nu12Cr | ParamId::Nu12D => ("-", 1.0),
            ParamId::MAdd => ("kg/m^2", 1.0),
            _ => ("GPa", 1e9),
        }
    }

    /// Table 3's adopted value, in SI.
    pub fn nominal(self) -> f64 {
        let table = match self {
            ParamId::RhoGfrp => 1800.0,
            ParamId::E1St | ParamId::E1Cr => 24.0,
            ParamId::E2St | ParamId::E2Cr => 7.0,
            ParamId::Nu12St | ParamId::Nu12Cr | ParamId::Nu12D => 0.23,
            ParamId::G12St | ParamId::G12Cr | ParamId::G12D => 3.0,
            ParamId::E1D => 20.5,
            ParamId::E2D => 8.0,
            ParamId::RhoCfrp => 1550.0,
            ParamId::E1C => 139.0,
            ParamId::RhoC => 2400.0,
            ParamId::EC => 34.5,
            ParamId::ES => 200.0,
            ParamId::MAdd => 2.0,
        };
        table * self.unit_scale().1
    }
}

/// One value per [`ParamId`], SI.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FeParams(pub [f64; N_PARAMS]);

impl FeParams {
    /// Table 3's adopted values.
    pub fn nominal() -> FeParams {
        FeParams(ParamId::ALL.map(ParamId::nominal))
    }

    pub fn get(&self, p: ParamId) -> f64 {
        self.0[p.index()]
    }

    pub fn set(&mut self, p: ParamId, v: f64) {
        self.0[p.index()] = v;
    }

    /// `self` with the chosen parameters replaced by `values`.
    pub fn with(&self, chosen: &[ParamId], values: &[f64]) -> FeParams {
        let mut out = *self;
        for (&p, &v) in chosen.iter().zip(values) {
            out.set(p, v);
        }
        out
    }
}

impl Default for FeParams {
    fn default() -> Self {
        FeParams::nominal()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip_and_order_matches_the_index() {
        for (i, p) in ParamId::ALL.into_iter().enumerate() {
            assert_eq!(p.index(), i);
            assert_eq!(ParamId::from_key(p.key()), Some(p));
            assert_eq!(ParamId::from_key(p.symbol()), Some(p));
        }
        assert_eq!(ParamId::from_key("bogus"), None);
        let n = FeParams::nominal();
        assert_eq!(n.get(ParamId::E1C), 139e9);
        assert_eq!(n.get(ParamId::RhoGfrp), 1800.0);
    }
}
