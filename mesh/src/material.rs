//! The wall's material record, in one form for every crate: the
//! hyperelastic constants of SPEC §4.2 (Table 3: μ and the three fibre
//! families' k₁, k₂) and the multipliers the electrophysiology and the
//! active strain apply to their healthy values. The parameters' sections
//! (`[material]`, the zones, the adhesion band) deserialise into it, the
//! regions stage gives one per cell, the bundle writes its fields
//! ([`Material::FIELDS`], in this order) and the solver reads them back.

use serde::{Deserialize, Serialize};

/// One cell's material. Every value is ≥ 0 and μ > 0 (the parameters'
/// rules check them where they are given).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Neo-Hookean shear modulus μ, kPa.
    pub mu: f64,
    pub k1_l: f64,
    pub k2_l: f64,
    pub k1_c: f64,
    pub k2_c: f64,
    pub k1_d: f64,
    pub k2_d: f64,
    /// Multiplier of the diffusion coefficients.
    pub d_scale: f64,
    /// Multiplier of the reaction terms.
    pub reaction_scale: f64,
    /// Multiplier of the active strain.
    pub contractility_scale: f64,
}

/// A material field of the bundle: its name, what it means and its units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldInfo {
    pub name: &'static str,
    pub meaning: &'static str,
    pub units: &'static str,
}

const fn info(name: &'static str, meaning: &'static str, units: &'static str) -> FieldInfo {
    FieldInfo {
        name,
        meaning,
        units,
    }
}

impl Material {
    /// The healthy wall of SPEC Table 3, with every multiplier 1.
    pub const HEALTHY: Material = Material {
        mu: 2.5,
        k1_l: 5.43,
        k2_l: 1.19,
        k1_c: 0.78,
        k2_c: 0.02,
        k1_d: 3.65,
        k2_d: 0.31,
        d_scale: 1.0,
        reaction_scale: 1.0,
        contractility_scale: 1.0,
    };

    /// An incompressible neo-Hookean solid, Ψ = μ(I₁ − 3): no fibres.
    pub fn neo_hookean(mu: f64) -> Material {
        Material {
            mu,
            k1_l: 0.0,
            k2_l: 1.0,
            k1_c: 0.0,
            k2_c: 1.0,
            k1_d: 0.0,
            k2_d: 1.0,
            ..Material::HEALTHY
        }
    }

    /// The per-cell fields, in the order of [`Material::values`].
    pub const FIELDS: [FieldInfo; 10] = [
        info("mu", "neo-Hookean shear modulus μ", "kPa"),
        info("k1_l", "longitudinal fibre stiffness k₁ˡ", "kPa"),
        info("k2_l", "longitudinal fibre exponent k₂ˡ", "1"),
        info("k1_c", "circumferential fibre stiffness k₁ᶜ", "kPa"),
        info("k2_c", "circumferential fibre exponent k₂ᶜ", "1"),
        info("k1_d", "diagonal fibre stiffness k₁ᵈ", "kPa"),
        info("k2_d", "diagonal fibre exponent k₂ᵈ", "1"),
        info(
            "d_scale",
            "multiplier of the diffusion coefficients D_s, D_i",
            "1",
        ),
        info("reaction_scale", "multiplier of the reaction terms", "1"),
        info(
            "contractility_scale",
            "multiplier of the active strain",
            "1",
        ),
    ];

    /// The values in the order of [`Material::FIELDS`].
    pub fn values(&self) -> [f64; 10] {
        [
            self.mu,
            self.k1_l,
            self.k2_l,
            self.k1_c,
            self.k2_c,
            self.k1_d,
            self.k2_d,
            self.d_scale,
            self.reaction_scale,
            self.contractility_scale,
        ]
    }

    /// The material of the values in the order of [`Material::FIELDS`].
    pub fn from_values(v: [f64; 10]) -> Material {
        let [mu, k1_l, k2_l, k1_c, k2_c, k1_d, k2_d, d_scale, reaction_scale, contractility_scale] =
            v;
        Material {
            mu,
            k1_l,
            k2_l,
            k1_c,
            k2_c,
            k1_d,
            k2_d,
            d_scale,
            reaction_scale,
            contractility_scale,
        }
    }

    /// The field names, in order.
    pub fn names() -> [&'static str; 10] {
        Material::FIELDS.map(|f| f.name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The field list, the values and the serialised record name the same
    /// constants in the same order.
    #[test]
    fn fields_values_and_serde_agree() {
        let v: [f64; 10] = std::array::from_fn(|k| k as f64 + 0.5);
        let m = Material::from_values(v);
        assert_eq!(m.values(), v);
        let json = serde_json::to_value(m).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        let mut names = Material::names().to_vec();
        names.sort_unstable();
        let mut keys_sorted = keys.clone();
        keys_sorted.sort_unstable();
        assert_eq!(keys_sorted, names);
        for (f, x) in Material::FIELDS.iter().zip(v) {
            assert_eq!(json[f.name].as_f64(), Some(x), "{}", f.name);
        }
        // a key the record does not have is refused
        let mut bad = json.clone();
        bad["k3_l"] = 1.0.into();
        assert!(serde_json::from_value::<Material>(bad).is_err());
    }
}
