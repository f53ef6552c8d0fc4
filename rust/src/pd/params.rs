//! PD material and model parameters: kernels, micromodulus, failure (docs/physics.md §1.2–1.4, §2).

use crate::{Error, Result};

/// Role of a PD particle in a substructure (docs/physics.md §5.3).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// Integrated by ADR (the unknowns of §3).
    Free = 0,
    /// Prescribed by the host auxiliary element, u = N(ξ) D^b (paper Eq. 11).
    Embedded = 1,
    /// Prescribed zero displacement (fictitious clamp layer, §8.1).
    Fixed = 2,
}

/// Micromodulus kernel g(ξ, δ) for ξ ≤ δ (docs/physics.md §1.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// g = 1 (I2 = 1/3, I3 = 1/4).
    Constant,
    /// g = 1 − ξ/δ (I2 = 1/12, I3 = 1/20).
    Conical,
    /// Huang–Lu–Qiao g = (1 − (ξ/δ)²)² (I2 = 8/105, I3 = 1/24); reproduces the paper's c0.
    Huang,
}

impl Kernel {
    /// g(q) with q = ξ/δ; 0 beyond the horizon (§1.3).
    pub fn g(self, q: f64) -> f64 {
        if !(0.0..=1.0).contains(&q) {
            return 0.0;
        }
        match self {
            Kernel::Constant => 1.0,
            Kernel::Conical => 1.0 - q,
            Kernel::Huang => {
                let a = 1.0 - q * q;
                a * a
            }
        }
    }

    /// I2 = ∫₀¹ g(q) q² dq (§1.2).
    pub fn i2(self) -> f64 {
        match self {
            Kernel::Constant => 1.0 / 3.0,
            Kernel::Conical => 1.0 / 12.0,
            Kernel::Huang => 8.0 / 105.0,
        }
    }

    /// I3 = ∫₀¹ g(q) q³ dq (§1.4).
    pub fn i3(self) -> f64 {
        match self {
            Kernel::Constant => 0.25,
            Kernel::Conical => 0.05,
            Kernel::Huang => 1.0 / 24.0,
        }
    }
}

/// Partial-volume factor convention β(ξ) (docs/physics.md §2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VolumeCorrection {
    /// β = 1 for |ξ| ≤ δ.
    None,
    /// MO14 linear: β = 1 for ξ ≤ δ − r, (δ + r − ξ)/(2r) above, r = dx/2 (default).
    Mo14Linear,
}

/// Reference energy density w∞ of the energy-method correction (docs/physics.md §2.2 step 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SurfaceReference {
    /// w∞ = W of a bulk PD node under the same load: interior factor exactly 1 (paper, default).
    BulkPd,
    /// w∞ = classical E ε̄²/(2(1−ν²)) (MO14; also corrects the bulk discretisation error).
    Classical,
}

/// How the two particle factors h(x_i), h(x_j) combine into a bond factor (docs/physics.md §2.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BondFactor {
    /// MO14 direction-dependent scalar G_ij = [(n_x/ḡ_x)² + (n_y/ḡ_y)²]^(−1/2) (default; central).
    Mo14,
    /// Paper Eq. 6–7 read literally: f ← diag(ḡ_x, ḡ_y)·f (non-central).
    PaperLiteral,
}

/// Surface correction (docs/physics.md §2.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SurfaceCorrection {
    /// No correction (G = 1).
    None,
    /// Energy method (paper Eq. 5) with a reference energy and a bond-factor combination.
    Energy {
        /// Reference energy density w∞.
        reference: SurfaceReference,
        /// Bond-factor combination.
        combination: BondFactor,
    },
}

/// Bond failure criterion (docs/physics.md §1.1, §1.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Failure {
    /// Critical stretch s0 given directly (the paper: 8e-5).
    CriticalStretch(f64),
    /// Fracture energy G0 (N/m): s0 = sqrt(G0 / (c0 δ⁴ I3)) with the areal c0 (§1.4).
    FractureEnergy(f64),
}

/// The force–stretch law of a bond (docs/physics.md §1.7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BondLaw {
    /// Linear up to s0, then broken at once (paper Eq. 3; the default).
    Brittle,
    /// Linear up to s0 = f_t/E, then linear softening to zero force at s1 (from the fracture
    /// energy, §1.7); irreversible damage per bond, unloading along the secant to the origin.
    Bilinear {
        /// Tensile strength f_t (Pa): the elastic limit stretch s0 = f_t/E.
        tensile_strength: f64,
    },
}

/// Pre-crack treatment (docs/physics.md §8.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotchMode {
    /// Remove the notch particles and cut every bond crossing the thickened notch (default).
    Cut,
    /// Remove the notch particles only (bonds may bridge the slit).
    RemovalOnly,
}

/// Parameters of a PD body (areal convention, Option A of docs/physics.md §1.3).
#[derive(Debug, Clone, PartialEq)]
pub struct PdParams {
    /// Young's modulus E (Pa).
    pub youngs_modulus: f64,
    /// Poisson's ratio; bond-based plane stress implies 1/3 (others refused).
    pub poissons_ratio: f64,
    /// Thickness t (m): converts force densities to nodal forces, F = b·dx²·t.
    pub thickness: f64,
    /// Grid spacing dx (m).
    pub spacing: f64,
    /// Horizon δ (m).
    pub horizon: f64,
    /// Micromodulus kernel.
    pub kernel: Kernel,
    /// Areal micromodulus c0 (N/m^5); `None` = from E, ν, δ (§1.2–1.3).
    pub micromodulus: Option<f64>,
    /// Failure criterion (the brittle s0, or the fracture energy of either law).
    pub failure: Failure,
    /// Bond law (brittle, or bilinear softening, §1.7).
    pub bond_law: BondLaw,
    /// Partial-volume convention.
    pub volume_correction: VolumeCorrection,
    /// Surface correction.
    pub surface_correction: SurfaceCorrection,
    /// Pre-crack treatment.
    pub notch: NotchMode,
    /// Whether bonds with a non-free end may break (§5.3; default true).
    pub boundary_bonds_breakable: bool,
    /// Safety factor of the ADR fictitious density (§3 item 1; default 5).
    pub adr_mass_factor: f64,
}

/// Largest horizon in grid spacings accepted (keeps the stencil and memory bounded).
pub const MAX_HORIZON_RATIO: f64 = 20.0;

impl PdParams {
    /// The paper's parameters (docs/physics.md §0, §4.1 of the paper): E = 22 GPa, ν = 1/3, t = 0.2 m,
    /// dx = 2 mm, δ = 3dx, Huang kernel, s0 = 8e-5, MO14 volume, energy correction (bulk PD, MO14).
    pub fn paper() -> PdParams {
        PdParams {
            youngs_modulus: 22e9,
            poissons_ratio: 1.0 / 3.0,
            thickness: 0.2,
            spacing: 0.002,
            horizon: 0.006,
            kernel: Kernel::Huang,
            micromodulus: None,
            failure: Failure::CriticalStretch(8e-5),
            bond_law: BondLaw::Brittle,
            volume_correction: VolumeCorrection::Mo14Linear,
            surface_correction: SurfaceCorrection::Energy {
                reference: SurfaceReference::BulkPd,
                combination: BondFactor::Mo14,
            },
            notch: NotchMode::Cut,
            boundary_bonds_breakable: true,
            adr_mass_factor: 5.0,
        }
    }

    /// Check every parameter; the message names the field.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64, name: &str| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidInput(format!(
                    "peridynamics: {name} must be finite and > 0, got {v}"
                )))
            }
        };
        pos(self.youngs_modulus, "youngs_modulus")?;
        pos(self.thickness, "thickness")?;
        pos(self.spacing, "spacing")?;
        pos(self.horizon, "horizon")?;
        pos(self.adr_mass_factor, "adr_mass_factor")?;
        let dnu = (self.poissons_ratio - 1.0 / 3.0).abs();
        if dnu.is_nan() || dnu > 1e-6 {
            return Err(Error::InvalidInput(format!(
                "peridynamics: bond-based plane-stress PD implies poissons_ratio = 1/3, got {}",
                self.poissons_ratio
            )));
        }
        let ratio = self.horizon / self.spacing;
        if !(1.0..=MAX_HORIZON_RATIO).contains(&ratio) {
            return Err(Error::InvalidInput(format!(
                "peridynamics: horizon/spacing must be in [1, {MAX_HORIZON_RATIO}], got {ratio}"
            )));
        }
        if let Some(c) = self.micromodulus {
            pos(c, "micromodulus")?;
        }
        match self.failure {
            Failure::CriticalStretch(s) => pos(s, "critical_stretch")?,
            Failure::FractureEnergy(g) => pos(g, "fracture_energy")?,
        }
        if let BondLaw::Bilinear { tensile_strength } = self.bond_law {
            pos(tensile_strength, "tensile_strength")?;
            if let Failure::CriticalStretch(_) = self.failure {
                return Err(Error::InvalidInput(
                    "peridynamics: bond_law = \"bilinear\" takes tensile_strength and \
                     fracture_energy, not critical_stretch"
                        .into(),
                ));
            }
            let (s0, s1) = (self.critical_stretch(), self.final_stretch());
            if s1.partial_cmp(&s0) != Some(std::cmp::Ordering::Greater) {
                return Err(Error::InvalidInput(format!(
                    "peridynamics: bond_law = \"bilinear\": fracture_energy {} N/m is too small \
                     for tensile_strength {tensile_strength} Pa: the final stretch s1 = {s1:.4e} \
                     must exceed the elastic limit s0 = tensile_strength/E = {s0:.4e} (raise \
                     fracture_energy above {:.4e} N/m or lower tensile_strength)",
                    self.fracture_energy_value().unwrap_or(f64::NAN),
                    self.brittle_energy(s0),
                )));
            }
        }
        // At least one grid offset inside the horizon must carry force (with g(δ) = 0, a horizon
        // of exactly one spacing leaves no bond: refuse it rather than build a body without bonds).
        let h = ratio.ceil() as i64;
        let carries = (-h..=h).any(|i| {
            (-h..=h).any(|j| {
                let xi = self.spacing * ((i * i + j * j) as f64).sqrt();
                (i, j) != (0, 0)
                    && xi <= self.horizon * (1.0 + 1e-9)
                    && self.micromodulus_at(xi) * self.beta(xi) > 0.0
            })
        });
        if !carries {
            return Err(Error::InvalidInput(format!(
                "peridynamics: no bond within the horizon {} m carries force with this kernel and \
                 spacing {} m (the kernel vanishes at the horizon): use a larger horizon",
                self.horizon, self.spacing
            )));
        }
        Ok(())
    }

    /// Areal micromodulus c0 (N/m^5): given, or 2E/((1−ν) π δ³ I2) (docs/physics.md §1.2, Option A of
    /// §1.3; 1.27656e18 for the paper's E, δ and the Huang kernel).
    pub fn micromodulus_areal(&self) -> f64 {
        self.micromodulus.unwrap_or_else(|| {
            let d = self.horizon;
            2.0 * self.youngs_modulus
                / ((1.0 - self.poissons_ratio)
                    * std::f64::consts::PI
                    * d
                    * d
                    * d
                    * self.kernel.i2())
        })
    }

    /// Critical stretch s0 (brittle: the break stretch, given or from the fracture energy,
    /// G0 = c0 s0² δ⁴ I3, §1.4; bilinear: the elastic limit f_t/E, §1.7).
    pub fn critical_stretch(&self) -> f64 {
        match (self.bond_law, self.failure) {
            (BondLaw::Bilinear { tensile_strength }, _) => tensile_strength / self.youngs_modulus,
            (BondLaw::Brittle, Failure::CriticalStretch(s)) => s,
            (BondLaw::Brittle, Failure::FractureEnergy(g0)) => self.brittle_stretch(g0),
        }
    }

    /// The brittle critical stretch of a fracture energy G: s_c = sqrt(G / (c0 δ⁴ I3)) (§1.4).
    pub fn brittle_stretch(&self, g: f64) -> f64 {
        (g / self.energy_scale()).sqrt()
    }

    /// c0 δ⁴ I3 (N/m): the fracture energy of a brittle body per squared critical stretch (§1.4).
    fn energy_scale(&self) -> f64 {
        let d = self.horizon;
        self.micromodulus_areal() * d * d * d * d * self.kernel.i3()
    }

    /// The fracture energy of brittle bonds breaking at `s0`: c0 s0² δ⁴ I3 (§1.4), the least
    /// G_F a bilinear law with elastic limit s0 accepts (then s1 = s0).
    pub fn brittle_energy(&self, s0: f64) -> f64 {
        self.energy_scale() * s0 * s0
    }

    /// The `fracture_energy` given, if any.
    pub fn fracture_energy_value(&self) -> Option<f64> {
        match self.failure {
            Failure::FractureEnergy(g) => Some(g),
            Failure::CriticalStretch(_) => None,
        }
    }

    /// Final stretch s1 at which a bond carries no force and is broken: the bilinear law's
    /// s1 = s_c(G_F)²/s0 (G_F = c0 s0 s1 δ⁴ I3, §1.7); the brittle law's s0.
    pub fn final_stretch(&self) -> f64 {
        let s0 = self.critical_stretch();
        match (self.bond_law, self.failure) {
            (BondLaw::Bilinear { .. }, Failure::FractureEnergy(g)) => {
                let sc = self.brittle_stretch(g);
                sc * sc / s0
            }
            _ => s0,
        }
    }

    /// Whether bonds soften (the bilinear law, §1.7).
    pub fn softening(&self) -> bool {
        matches!(self.bond_law, BondLaw::Bilinear { .. })
    }

    /// Partial-volume factor β(ξ) (§2.1), r = dx/2; 0 outside the family |ξ| ≤ δ(1 + 1e-9).
    pub fn beta(&self, xi: f64) -> f64 {
        let d = self.horizon;
        if xi > d * (1.0 + 1e-9) {
            return 0.0;
        }
        match self.volume_correction {
            VolumeCorrection::None => 1.0,
            VolumeCorrection::Mo14Linear => {
                let r = 0.5 * self.spacing;
                if xi <= d - r {
                    1.0
                } else {
                    ((d + r - xi) / (2.0 * r)).min(1.0)
                }
            }
        }
    }

    /// Micromodulus c(ξ) = c0 g(ξ/δ) (N/m^5, areal).
    pub fn micromodulus_at(&self, xi: f64) -> f64 {
        // q is clamped to 1 so that the family tolerance δ(1 + 1e-9) keeps g(δ) of the constant kernel.
        let q = (xi / self.horizon).min(1.0);
        if xi > self.horizon * (1.0 + 1e-9) {
            return 0.0;
        }
        self.micromodulus_areal() * self.kernel.g(q)
    }

    /// ADR fictitious density λ = ¼ Δt² π δ² c0/dx · factor with Δt = 1 (docs/physics.md §3 item 1;
    /// 9.0234e16 for the paper).
    pub fn adr_density(&self) -> f64 {
        super::adr::fictitious_density(self)
    }
}
