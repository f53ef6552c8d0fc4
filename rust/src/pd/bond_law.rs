//! The force–stretch law of a bond and its failure parameters (docs/physics.md §1.1, §1.4, §1.7):
//! brittle bonds break at a critical stretch (given, or from the fracture energy); softening bonds
//! (bilinear, trilinear) take a tensile strength and a fracture energy, and the type has no place
//! for a critical stretch. The deck keys each law takes, and the words of a refusal, are
//! [`BondLaw::key_refusals`]: the deck validation asks for them (`_core.bond_law_refusals`) and the
//! configuration conversion builds the law through [`BondLaw::from_keys`].

/// Failure criterion of a brittle bond (docs/physics.md §1.1, §1.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Failure {
    /// Critical stretch s0 given directly (the paper: 8e-5).
    CriticalStretch(f64),
    /// Fracture energy G0 (N/m): s0 = sqrt(G0 / (c0 δ⁴ I3)) with the areal c0 (§1.4).
    FractureEnergy(f64),
}

/// The force–stretch law of a bond with its failure parameters (docs/physics.md §1.7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BondLaw {
    /// Linear up to s0, then broken at once (paper Eq. 3; the default): s0 given, or from the
    /// fracture energy (§1.4).
    Brittle(Failure),
    /// Linear up to s0 = f_t/E, then linear softening to zero force at s1 (from the fracture
    /// energy, §1.7); irreversible damage per bond, unloading along the secant to the origin.
    Bilinear {
        /// Tensile strength f_t (Pa): the elastic limit stretch s0 = f_t/E (or the material's
        /// strength, [`StrengthOf::Material`]).
        tensile_strength: f64,
        /// Fracture energy G_F (N/m): the final stretch s1 (§1.7).
        fracture_energy: f64,
    },
    /// Linear up to s0, then two straight softening branches in the proportions of Petersson's
    /// concrete curve (a knee at a third of the peak force, §1.7), zero force at s1; the same
    /// energy as the bilinear law of the same f_t and G_F, irreversible damage, secant unloading.
    Trilinear {
        /// Tensile strength f_t (Pa), as for [`BondLaw::Bilinear`].
        tensile_strength: f64,
        /// Fracture energy G_F (N/m), as for [`BondLaw::Bilinear`].
        fracture_energy: f64,
    },
}

/// Which bond law, without its parameters: the deck's `peridynamics.bond_law`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BondLawKind {
    /// [`BondLaw::Brittle`].
    Brittle,
    /// [`BondLaw::Bilinear`].
    Bilinear,
    /// [`BondLaw::Trilinear`].
    Trilinear,
}

impl BondLawKind {
    /// Every kind, in the deck table's order of `peridynamics.bond_law`'s values.
    pub const ALL: [BondLawKind; 3] = [
        BondLawKind::Brittle,
        BondLawKind::Bilinear,
        BondLawKind::Trilinear,
    ];

    /// The deck name (`peridynamics.bond_law`).
    pub fn name(self) -> &'static str {
        match self {
            BondLawKind::Brittle => "brittle",
            BondLawKind::Bilinear => "bilinear",
            BondLawKind::Trilinear => "trilinear",
        }
    }
}

/// Which of the failure keys of `[peridynamics]` a deck gives (docs/deck.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FailureKeys {
    /// `critical_stretch`.
    pub critical_stretch: bool,
    /// `fracture_energy`.
    pub fracture_energy: bool,
    /// `tensile_strength`.
    pub tensile_strength: bool,
    /// `tensile_strength_of`.
    pub tensile_strength_of: bool,
}

/// A refusal of the failure keys: the deck key and what is wrong with it.
pub type KeyRefusal = (&'static str, String);

impl BondLaw {
    /// The law's kind (its deck name is [`BondLawKind::name`]).
    pub fn kind(&self) -> BondLawKind {
        match self {
            BondLaw::Brittle(_) => BondLawKind::Brittle,
            BondLaw::Bilinear { .. } => BondLawKind::Bilinear,
            BondLaw::Trilinear { .. } => BondLawKind::Trilinear,
        }
    }

    /// The tensile strength f_t of a softening law; None for brittle bonds.
    pub fn tensile_strength(&self) -> Option<f64> {
        match *self {
            BondLaw::Brittle(_) => None,
            BondLaw::Bilinear {
                tensile_strength, ..
            }
            | BondLaw::Trilinear {
                tensile_strength, ..
            } => Some(tensile_strength),
        }
    }

    /// The fracture energy given, if any (a softening law's G_F, or the G0 of brittle bonds
    /// whose s0 comes from it).
    pub fn fracture_energy(&self) -> Option<f64> {
        match *self {
            BondLaw::Brittle(Failure::FractureEnergy(g))
            | BondLaw::Bilinear {
                fracture_energy: g, ..
            }
            | BondLaw::Trilinear {
                fracture_energy: g, ..
            } => Some(g),
            BondLaw::Brittle(Failure::CriticalStretch(_)) => None,
        }
    }

    /// Why the failure keys `given` do not make a bond law of kind `kind`, each refusal a deck key
    /// and its message (empty if they do): brittle bonds take exactly one of `critical_stretch`
    /// and `fracture_energy` (required only when the method `required_by` has PD), not the
    /// softening laws' `tensile_strength` and `tensile_strength_of`; the softening laws take
    /// `tensile_strength` and `fracture_energy`, not `critical_stretch`.
    pub fn key_refusals(
        kind: BondLawKind,
        given: FailureKeys,
        required_by: Option<&str>,
    ) -> Vec<KeyRefusal> {
        let mut out = Vec::new();
        if kind == BondLawKind::Brittle {
            for (key, is) in [
                ("peridynamics.tensile_strength", given.tensile_strength),
                (
                    "peridynamics.tensile_strength_of",
                    given.tensile_strength_of,
                ),
            ] {
                if is {
                    out.push((
                        key,
                        "only for the softening bond laws (bilinear, trilinear); brittle bonds \
                         break at critical_stretch, or at the s0 of fracture_energy"
                            .to_string(),
                    ));
                }
            }
            match (given.critical_stretch, given.fracture_energy, required_by) {
                (true, true, _) => out.push((
                    "peridynamics.fracture_energy",
                    "give exactly one of critical_stretch or fracture_energy, not both".to_string(),
                )),
                (false, false, Some(method)) => out.push((
                    "peridynamics.critical_stretch",
                    format!("required for method {method}: critical_stretch or fracture_energy"),
                )),
                _ => {}
            }
            return out;
        }
        let law = format!("bond_law = \"{}\"", kind.name());
        if given.critical_stretch {
            out.push((
                "peridynamics.critical_stretch",
                format!(
                    "not with {law}, which takes tensile_strength (the elastic limit s0) and \
                     fracture_energy (the final stretch s1)"
                ),
            ));
        }
        if !given.tensile_strength || !given.fracture_energy {
            out.push((
                if given.tensile_strength {
                    "peridynamics.fracture_energy"
                } else {
                    "peridynamics.tensile_strength"
                },
                format!("{law} needs both tensile_strength and fracture_energy"),
            ));
        }
        out
    }

    /// The bond law of kind `kind` from the deck's `critical_stretch`, `fracture_energy` and
    /// `tensile_strength` for the method `method`, or the first of [`BondLaw::key_refusals`].
    pub fn from_keys(
        kind: BondLawKind,
        critical_stretch: Option<f64>,
        fracture_energy: Option<f64>,
        tensile_strength: Option<f64>,
        method: &str,
    ) -> Result<BondLaw, KeyRefusal> {
        use BondLawKind as K;
        match (kind, critical_stretch, fracture_energy, tensile_strength) {
            (K::Brittle, Some(s), None, None) => Ok(BondLaw::Brittle(Failure::CriticalStretch(s))),
            (K::Brittle, None, Some(g), None) => Ok(BondLaw::Brittle(Failure::FractureEnergy(g))),
            (K::Bilinear, None, Some(fracture_energy), Some(tensile_strength)) => {
                Ok(BondLaw::Bilinear {
                    tensile_strength,
                    fracture_energy,
                })
            }
            (K::Trilinear, None, Some(fracture_energy), Some(tensile_strength)) => {
                Ok(BondLaw::Trilinear {
                    tensile_strength,
                    fracture_energy,
                })
            }
            _ => {
                let given = FailureKeys {
                    critical_stretch: critical_stretch.is_some(),
                    fracture_energy: fracture_energy.is_some(),
                    tensile_strength: tensile_strength.is_some(),
                    tensile_strength_of: false,
                };
                // Every combination not built above has a refusal (the test below).
                Err(Self::key_refusals(kind, given, Some(method))
                    .into_iter()
                    .next()
                    .unwrap_or(("peridynamics.bond_law", "no bond law of these keys".into())))
            }
        }
    }
}

/// What the `tensile_strength` f_t of a softening law is the strength of (docs/physics.md §1.7,
/// docs/decisions.md "Softening bonds").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StrengthOf {
    /// Of a bond: its elastic limit is s0 = f_t/E (the default).
    Bond,
    /// Of the material: s0 = f_t/(κ E), κ the peak of the homogeneous uniaxial response of a bulk
    /// particle's bond family per E s0, so that the PD material carries f_t in uniaxial tension.
    Material,
}

/// Petersson's bilinear concrete softening (σ against crack opening w: ft at w = 0, ft/3 at
/// w = 0.8 G_F/ft, 0 at w = 3.6 G_F/ft) in units of the opening 2 G_F/ft where linear softening
/// of the same G_F ends: the knee at 0.4 of it, with a third of the force, the end at 1.8 of it
/// (docs/physics.md §1.7; [`BondLaw::Trilinear`]).
pub const PETERSSON_KNEE: [f64; 2] = [0.4, 1.0 / 3.0];
/// The end of Petersson's softening in units of linear softening's (see [`PETERSSON_KNEE`]).
pub const PETERSSON_END: f64 = 1.8;

/// The envelope of a softening bond law (docs/physics.md §1.7), force per c against stretch: c s
/// up to the elastic limit `s0`, then falling to zero at the final stretch `s1`, straight
/// (`bond_law = "bilinear"`) or through a `knee` (stretch, force per c) between two straight
/// branches (`"trilinear"`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Softening {
    /// Elastic limit stretch s0.
    pub s0: f64,
    /// Final stretch s1: no force, the bond is broken.
    pub s1: f64,
    /// The knee (s_k, f_k/c) of a two-branch softening, s0 < s_k < s1, 0 < f_k < s0.
    pub knee: Option<[f64; 2]>,
}

impl Softening {
    /// Secant factor 1 − d of a softening bond whose largest stretch is `sm` (docs/physics.md §1.7):
    /// 1 up to s0, 0 from s1, between them the envelope's force per c at `sm` over `sm` (linear
    /// softening: s0 (s1 − sm) / (sm (s1 − s0))), so that the force c (1 − d) s lies on the envelope
    /// at s = sm and unloads along the secant to the origin.
    #[inline]
    pub fn secant_factor(self, sm: f64) -> f64 {
        let Softening { s0, s1, knee } = self;
        if sm <= s0 {
            1.0
        } else if sm >= s1 {
            0.0
        } else {
            match knee {
                None => s0 * (s1 - sm) / (sm * (s1 - s0)),
                Some([sk, fk]) if sm <= sk => (s0 + (fk - s0) * (sm - s0) / (sk - s0)) / sm,
                Some([sk, fk]) => fk * (s1 - sm) / (sm * (s1 - sk)),
            }
        }
    }

    /// The work to break a bond per c |ξ|: the area under the envelope from 0 to s1 (½ s0 s1 for
    /// linear softening; the same for the trilinear law of the same G_F, §1.7).
    pub fn work(&self) -> f64 {
        let (s0, s1) = (self.s0, self.s1);
        match self.knee {
            Some([sk, fk]) => 0.5 * s0 * s0 + 0.5 * (s0 + fk) * (sk - s0) + 0.5 * fk * (s1 - sk),
            None => 0.5 * s0 * s1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A combination of the failure keys builds a law exactly when it has no refusal, and the
    /// law built keeps the values given; a softening law never has a critical stretch.
    #[test]
    fn the_keys_build_a_law_exactly_when_none_is_refused() {
        let mut built = 0;
        for kind in BondLawKind::ALL {
            for bits in 0..8u8 {
                let pick = |b: u8, v: f64| (bits & b != 0).then_some(v);
                let (s0, g, ft) = (pick(1, 8e-5), pick(2, 100.0), pick(4, 3e6));
                let given = FailureKeys {
                    critical_stretch: s0.is_some(),
                    fracture_energy: g.is_some(),
                    tensile_strength: ft.is_some(),
                    tensile_strength_of: false,
                };
                let refused = BondLaw::key_refusals(kind, given, Some("nsm"));
                match BondLaw::from_keys(kind, s0, g, ft, "nsm") {
                    Ok(law) => {
                        built += 1;
                        assert!(refused.is_empty(), "{kind:?} {bits}: {refused:?}");
                        assert_eq!(law.kind(), kind);
                        assert_eq!(law.tensile_strength(), ft);
                        if kind != BondLawKind::Brittle {
                            assert_eq!((s0, law.fracture_energy()), (None, g));
                        }
                    }
                    Err(first) => assert_eq!(Some(&first), refused.first(), "{kind:?} {bits}"),
                }
            }
        }
        // brittle: s0 alone or G0 alone; each softening law: f_t with G_F
        assert_eq!(built, 4);
    }

    #[test]
    fn the_kinds_are_the_deck_tables_bond_laws() {
        let names: Vec<_> = BondLawKind::ALL.iter().map(|k| k.name()).collect();
        let table = crate::deck_keys::deck_key("peridynamics.bond_law").unwrap();
        assert_eq!(names, table.choices);
    }

    #[test]
    fn a_softening_law_with_a_critical_stretch_names_the_key() {
        let given = FailureKeys {
            critical_stretch: true,
            fracture_energy: true,
            tensile_strength: true,
            tensile_strength_of: false,
        };
        let r = BondLaw::key_refusals(BondLawKind::Trilinear, given, None);
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].0, "peridynamics.critical_stretch");
        assert!(
            r[0].1.starts_with("not with bond_law = \"trilinear\""),
            "{}",
            r[0].1
        );
        // brittle bonds need s0 or G0 only where a method has PD
        let none = FailureKeys::default();
        assert!(BondLaw::key_refusals(BondLawKind::Brittle, none, None).is_empty());
        let r = BondLaw::key_refusals(BondLawKind::Brittle, none, Some("fullpd"));
        assert_eq!(r[0].0, "peridynamics.critical_stretch");
        assert!(r[0].1.contains("method fullpd"), "{}", r[0].1);
    }
}
