//! PD material and model parameters: kernels, micromodulus, the bond law's stretches
//! (docs/physics.md §1.2–1.4, §1.7, §2); the bond law itself is [`super::bond_law`].

use super::bond_law::{BondLaw, Failure, Softening, StrengthOf, PETERSSON_END, PETERSSON_KNEE};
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
    /// Bond law with its failure parameters (brittle with s0 or G0, or bilinear or trilinear
    /// softening with f_t and G_F, §1.4, §1.7).
    pub bond_law: BondLaw,
    /// What a softening law's `tensile_strength` is the strength of (§1.7; default the bond's).
    pub tensile_strength_of: StrengthOf,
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
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(8e-5)),
            tensile_strength_of: StrengthOf::Bond,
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
        if let BondLaw::Brittle(Failure::CriticalStretch(s)) = self.bond_law {
            pos(s, "critical_stretch")?;
        }
        if let Some(g) = self.fracture_energy_value() {
            pos(g, "fracture_energy")?;
        }
        // A softening law has no critical stretch: its type has no place for one.
        if let Some(tensile_strength) = self.tensile_strength() {
            let name = self.bond_law_name();
            pos(tensile_strength, "tensile_strength")?;
            let s0 = self.critical_stretch();
            let s1 = self.final_stretch();
            if s1.partial_cmp(&s0) != Some(std::cmp::Ordering::Greater) {
                let limit = match self.tensile_strength_of {
                    StrengthOf::Bond => "tensile_strength/E",
                    StrengthOf::Material => "tensile_strength/(κ E)",
                };
                return Err(Error::InvalidInput(format!(
                    "peridynamics: bond_law = \"{name}\": fracture_energy {} N/m is too small \
                     for tensile_strength {tensile_strength} Pa: the final stretch s1 = {s1:.4e} \
                     must exceed the elastic limit s0 = {limit} = {s0:.4e} (raise \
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
    /// G0 = c0 s0² δ⁴ I3, §1.4; softening: the elastic limit f_t/E, or f_t/(κ E) when f_t is the
    /// material's strength, §1.7).
    pub fn critical_stretch(&self) -> f64 {
        match self.bond_law {
            BondLaw::Brittle(Failure::CriticalStretch(s)) => s,
            BondLaw::Brittle(Failure::FractureEnergy(g0)) => self.brittle_stretch(g0),
            BondLaw::Bilinear {
                tensile_strength: ft,
                ..
            }
            | BondLaw::Trilinear {
                tensile_strength: ft,
                ..
            } => match self.tensile_strength_of {
                StrengthOf::Bond => ft / self.youngs_modulus,
                StrengthOf::Material => {
                    ft / (self.material_strength_factor() * self.youngs_modulus)
                }
            },
        }
    }

    /// The tensile strength f_t of a softening law; None for brittle bonds.
    pub fn tensile_strength(&self) -> Option<f64> {
        self.bond_law.tensile_strength()
    }

    /// The deck name of the bond law (messages).
    pub fn bond_law_name(&self) -> &'static str {
        self.bond_law.kind().name()
    }

    /// The softening envelope of elastic limit `s0` and fracture energy `g` (§1.7): the linear
    /// law ends at s_c(G)²/s0 (its work ½ c s0 s1 |ξ| is the brittle ½ c s_c² |ξ|); the trilinear
    /// law spreads the same softening work over Petersson's two branches.
    fn envelope(&self, s0: f64, g: f64) -> Softening {
        let sc = self.brittle_stretch(g);
        let lin = sc * sc / s0;
        match self.bond_law {
            BondLaw::Trilinear { .. } => {
                let span = lin - s0;
                Softening {
                    s0,
                    s1: s0 + PETERSSON_END * span,
                    knee: Some([s0 + PETERSSON_KNEE[0] * span, PETERSSON_KNEE[1] * s0]),
                }
            }
            _ => Softening {
                s0,
                s1: lin,
                knee: None,
            },
        }
    }

    /// The softening law of the bonds (§1.7); None for brittle bonds.
    pub fn softening_law(&self) -> Option<Softening> {
        let g = self.fracture_energy_value()?;
        self.tensile_strength()?;
        Some(self.envelope(self.critical_stretch(), g))
    }

    /// κ: the uniaxial tensile strength of the PD material per E s0 for this law (§1.7), found
    /// by fixed-point iteration s0 = f_t/(κ E), κ = [`PdParams::homogeneous_uniaxial_peak`] of
    /// the envelope at that s0 (each law's κ depends weakly on s1/s0, so a few rounds converge
    /// to 1e-12). Memoised per parameter set: bodies are built often and this costs 0.1–0.5 s
    /// (release build, δ = 3 dx).
    pub fn material_strength_factor(&self) -> f64 {
        use std::sync::Mutex;
        static MEMO: Mutex<Vec<(String, f64)>> = Mutex::new(Vec::new());
        let (Some(ft), Some(g)) = (self.tensile_strength(), self.fracture_energy_value()) else {
            return 1.0;
        };
        let key = format!("{self:?}");
        if let Some(&(_, k)) = MEMO
            .lock()
            .ok()
            .and_then(|m| m.iter().find(|(k, _)| *k == key).cloned())
            .as_ref()
        {
            return k;
        }
        let mut kappa = 1.0;
        for _ in 0..50 {
            let s0 = ft / (kappa * self.youngs_modulus);
            let next = self.homogeneous_uniaxial_peak(self.envelope(s0, g)).0;
            let done = (next - kappa).abs() <= 1e-12 * next;
            kappa = next;
            if done {
                break;
            }
        }
        if let Ok(mut m) = MEMO.lock() {
            if m.len() >= 64 {
                m.clear();
            }
            m.push((key, kappa));
        }
        kappa
    }

    /// The homogeneous uniaxial-stress response of the bond family of one bulk particle of this
    /// lattice (§1.7) under the softening law `law`: a ramp of axial strain to 20 s0 in steps of
    /// s0/80 (stopped once the stress has fallen to 0.8 of its peak), the lateral strain found by
    /// bisection so that σ_yy = 0, every bond on its envelope
    /// with its largest stretch kept (secant unloading, compression undamaged). Returns (peak
    /// σ_xx / (E s0), axial strain at the peak / s0), σ in the lattice's own units: the sum
    /// ½ Σ c β V |ξ| f n n, with E its elastic uniaxial modulus C11 − C12²/C11 (the lattice's E,
    /// within the quadrature error of the kernel's E).
    pub fn homogeneous_uniaxial_peak(&self, law: Softening) -> (f64, f64) {
        let s0 = law.s0;
        let (dx, m) = (self.spacing, (self.horizon / self.spacing).ceil() as i64);
        // Per bond: its direction and weight g β |ξ| (the common factors cancel in σ / E).
        let mut fam: Vec<([f64; 2], f64)> = Vec::new();
        for a in -m..=m {
            for b in -m..=m {
                let l = (a as f64).hypot(b as f64) * dx;
                if (a, b) == (0, 0) || l > self.horizon * (1.0 + 1e-9) {
                    continue;
                }
                let w = self.micromodulus_at(l) * self.beta(l) * l;
                if w > 0.0 {
                    fam.push(([a as f64 * dx / l, b as f64 * dx / l], w));
                }
            }
        }
        let force = |s: f64, sm: f64| -> f64 {
            if s <= 0.0 {
                s
            } else {
                law.secant_factor(sm.max(s)) * s
            }
        };
        let mut sm = vec![0.0; fam.len()];
        let stress = |ex: f64, ey: f64, sm: &[f64], st: &mut Vec<f64>| -> [f64; 2] {
            let mut sig = [0.0; 2];
            st.clear();
            for (k, &(n, w)) in fam.iter().enumerate() {
                let s = ex * n[0] * n[0] + ey * n[1] * n[1];
                let f = force(s, sm[k]);
                sig[0] += w * f * n[0] * n[0];
                sig[1] += w * f * n[1] * n[1];
                st.push(s);
            }
            sig
        };
        let (c11, c12) = fam.iter().fold((0.0, 0.0), |(a, b), &(n, w)| {
            (a + w * n[0].powi(4), b + w * n[0] * n[0] * n[1] * n[1])
        });
        let e = c11 - c12 * c12 / c11;
        let (mut best, mut at) = (0.0f64, 0.0);
        let mut st = Vec::with_capacity(fam.len());
        let steps = 1600;
        for i in 1..=steps {
            let ex = 20.0 * s0 * i as f64 / steps as f64;
            let (mut lo, mut hi) = (-ex, ex);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if stress(ex, mid, &sm, &mut st)[1] > 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let sig = stress(ex, 0.5 * (lo + hi), &sm, &mut st);
            for (a, &b) in sm.iter_mut().zip(&st) {
                if b > s0 {
                    *a = a.max(b);
                }
            }
            if sig[0] / (e * s0) > best {
                best = sig[0] / (e * s0);
                at = ex / s0;
            } else if sig[0] / (e * s0) < 0.8 * best {
                // well past the peak: every bond is softening or unloading, the stress only falls
                break;
            }
        }
        (best, at)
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

    /// The `fracture_energy` given, if any (a softening law's G_F, or a brittle law's G0).
    pub fn fracture_energy_value(&self) -> Option<f64> {
        self.bond_law.fracture_energy()
    }

    /// Final stretch s1 at which a bond carries no force and is broken: the softening laws' end
    /// (bilinear s1 = s_c(G_F)²/s0, G_F = c0 s0 s1 δ⁴ I3; trilinear s0 + 1.8 (s_c²/s0 − s0), §1.7);
    /// the brittle law's s0.
    pub fn final_stretch(&self) -> f64 {
        match self.softening_law() {
            Some(law) => law.s1,
            None => self.critical_stretch(),
        }
    }

    /// Whether bonds soften (the bilinear and trilinear laws, §1.7).
    pub fn softening(&self) -> bool {
        self.tensile_strength().is_some()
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
    ///
    /// MO14's pattern (the bond stiffness c/|ξ| ≈ c/dx over the horizon, safety factor 5 by
    /// default), the same for every DOF, so that the explicit pseudo-time step Δt = 1 is stable.
    pub fn adr_density(&self) -> f64 {
        0.25 * std::f64::consts::PI * self.horizon * self.horizon * self.micromodulus_areal()
            / self.spacing
            * self.adr_mass_factor
    }
}
