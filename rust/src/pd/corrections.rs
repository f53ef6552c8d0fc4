//! The energy-method surface correction (paper Eqs. 5–7, docs/physics.md §2.2–2.3): factors
//! h_x, h_y per free particle from the strain energy of two uniaxial loadings, and the bond
//! coefficient c0 g β A · G_ij of each intact bond from the factors of its ends. The partial-volume
//! factor β (§2.1) is part of the per-offset constants of the stencil (`PdParams::beta`).

use super::body::PdBody;
use super::kernel::ALIVE;
use super::params::{BondFactor, Role, SurfaceCorrection, SurfaceReference};
use super::stencil::Stencil;

/// Strain ε̄ of the energy-method loadings (docs/physics.md §2.2).
const SURFACE_STRAIN: f64 = 1e-3;

/// Strain energy ¼ c0 g β A s² |ξ| one end of bond k receives under the uniaxial loading
/// u = ε̄ x_dir (docs/physics.md §2.2 steps 2–3): the bond's stretch under that loading, in the
/// same operations as the bond pass.
fn loading_energy(st: &Stencil, k: usize, dir: usize, e: f64) -> f64 {
    let mut d = st.xi[k];
    d[dir] *= 1.0 + e;
    let s = (d[0].hypot(d[1]) - st.len[k]) * st.inv_len[k];
    0.25 * st.cba[k] * s * s * st.len[k]
}

/// Surface factor h = w∞ / W of a particle whose loading energy is `w` (docs/physics.md §2.2
/// step 4): a particle within round-off of the complete-family energy `wb` gets exactly the bulk
/// factor w∞ / wb, so that all bulk bonds share one coefficient; a particle without energy
/// (no intact bond) keeps 1.
fn surface_factor(w: f64, wb: f64, winf: f64) -> f64 {
    if (w - wb).abs() <= 1e-12 * wb {
        winf / wb
    } else if w > 0.0 {
        winf / w
    } else {
        1.0
    }
}

/// MO14's direction-dependent bond factor G_ij = [(n_x/ḡ_x)² + (n_y/ḡ_y)²]^(−1/2) for the
/// reference direction n and the mean factors ḡ of the two ends (docs/physics.md §2.3): it
/// keeps the bond force central.
fn mo14_bond_factor(n: [f64; 2], g: [f64; 2]) -> f64 {
    let (a, b) = (n[0] / g[0], n[1] / g[1]);
    1.0 / (a * a + b * b).sqrt()
}

impl PdBody {
    /// Energy-method factors h_x, h_y on free particles (§2.2) and bond coefficients (§2.3).
    pub(super) fn apply_surface_correction(&mut self) {
        let SurfaceCorrection::Energy {
            reference,
            combination,
        } = self.params.surface_correction
        else {
            return;
        };
        let (wx, wy) = self.loading_energies();
        // W of a particle with a complete family, summed per offset.
        let (wbx, wby) = self.complete_family_energy();
        let (winf_x, winf_y) = match reference {
            SurfaceReference::BulkPd => (wbx, wby),
            SurfaceReference::Classical => {
                let e = SURFACE_STRAIN;
                let nu = self.params.poissons_ratio;
                let wc = self.params.youngs_modulus * e * e / (2.0 * (1.0 - nu * nu));
                (wc, wc)
            }
        };
        for p in 0..self.x.len() {
            let s = self.slot[p];
            if self.role[p] == Role::Free {
                self.h[p] = [
                    surface_factor(wx[s], wbx, winf_x),
                    surface_factor(wy[s], wby, winf_y),
                ];
            }
        }
        if combination == BondFactor::PaperLiteral {
            self.bcy = Some(vec![0.0; self.bc.len()]);
        }
        let mut updates = Vec::new();
        self.for_each_bond(|k, bi, si, sj, body| {
            if body.status[bi] == ALIVE {
                updates.push((bi, body.bond_coefficients(k, si, sj)));
            }
        });
        for (bi, (cx, cy)) in updates {
            self.bc[bi] = cx;
            if let Some(bcy) = self.bcy.as_mut() {
                bcy[bi] = cy;
            }
        }
    }

    /// Energies W_x, W_y per slot under the two loadings, over the intact bonds of the notched
    /// body (docs/physics.md §2.2 steps 1–3).
    fn loading_energies(&self) -> (Vec<f64>, Vec<f64>) {
        let e = SURFACE_STRAIN;
        let nslots = self.pslot.len();
        let mut wx = vec![0.0; nslots];
        let mut wy = vec![0.0; nslots];
        self.for_each_bond(|k, bi, si, sj, body| {
            if body.status[bi] == ALIVE {
                let (a, b) = (
                    loading_energy(&body.st, k, 0, e),
                    loading_energy(&body.st, k, 1, e),
                );
                wx[si] += a;
                wx[sj] += a;
                wy[si] += b;
                wy[sj] += b;
            }
        });
        (wx, wy)
    }

    /// W_x, W_y of a particle with a complete family (both bonds of every offset), summed per
    /// offset: the paper's reference w∞ (docs/physics.md §2.2 step 4).
    fn complete_family_energy(&self) -> (f64, f64) {
        let e = SURFACE_STRAIN;
        let (mut a, mut b) = (0.0, 0.0);
        for k in 0..self.nk {
            a += 2.0 * loading_energy(&self.st, k, 0, e);
            b += 2.0 * loading_energy(&self.st, k, 1, e);
        }
        (a, b)
    }

    /// Surface factors of the particle at slot s (1 for absent or non-free).
    fn h_slot(&self, s: usize) -> [f64; 2] {
        let p = self.pslot[s];
        if p == u32::MAX {
            [1.0, 1.0]
        } else {
            self.h[p as usize]
        }
    }

    /// (x, y) coefficients c0 g β A · factor of bond k from slot si to sj (§2.3).
    pub(super) fn bond_coefficients(&self, k: usize, si: usize, sj: usize) -> (f64, f64) {
        self.coefficient_for(k, self.h_slot(si), self.h_slot(sj))
    }

    /// (x, y) coefficients of offset k between particles with factors hi and hj (§2.3).
    fn coefficient_for(&self, k: usize, hi: [f64; 2], hj: [f64; 2]) -> (f64, f64) {
        let base = self.st.cba[k];
        let SurfaceCorrection::Energy { combination, .. } = self.params.surface_correction else {
            return (base, base);
        };
        let g = [0.5 * (hi[0] + hj[0]), 0.5 * (hi[1] + hj[1])];
        match combination {
            BondFactor::Mo14 => {
                let n = [
                    self.st.xi[k][0] * self.st.inv_len[k],
                    self.st.xi[k][1] * self.st.inv_len[k],
                ];
                let gij = mo14_bond_factor(n, g);
                (base * gij, base * gij)
            }
            BondFactor::PaperLiteral => (base * g[0], base * g[1]),
        }
    }

    /// Energy-method factors (h_x, h_y) per particle (1 on non-free, or without correction).
    pub fn surface_factors(&self) -> &[[f64; 2]] {
        &self.h
    }
}
