//! Softening bonds at equilibrium (docs/physics.md §1.7): the secant iteration of a region and
//! its low-rank secant (block Woodbury) terms between factorisations.

use std::time::Instant;

use faer::{Mat, Par, Side};

use super::region::{CondensedRegion, SecantTerms};
use crate::pd::body::PdBody;
use crate::{Error, Result};

/// Secant iteration of softening bonds (docs/physics.md §1.7): converged when no bond's largest
/// stretch rises by more than this × (s1 − s0).
pub const SECANT_TOL: f64 = 1e-6;
/// Secant iteration: at most this many rounds per solve.
pub const SECANT_MAX_ROUNDS: usize = 200;
/// Secant rounds between factorisations (docs/decisions.md "Softening bonds"): the bonds whose
/// secant stiffness differs from the factor's enter G and S as one block Woodbury term of rank m
/// (one column of K_ff⁻¹ C per bond, an m × m dense solve per round); past this many bonds the
/// region is factorised afresh.
pub const SECANT_RANK_MAX: usize = 1024;

impl CondensedRegion {
    /// Softening bonds (docs/physics.md §1.7, docs/decisions.md "Softening bonds at
    /// equilibrium"): the secant iteration at `d`, [`CondensedRegion::soften`] until no largest
    /// stretch rises by more than [`SECANT_TOL`] × (s1 − s0). No watch: every bond is evaluated
    /// at every solve. Returns the bonds broken (at s1).
    pub(super) fn equilibrate_secant(&mut self, body: &mut PdBody, d: &[f64]) -> Result<usize> {
        self.stats.evaluations += 1;
        let mut broken = 0;
        for _ in 0..SECANT_MAX_ROUNDS {
            let (raised, b, largest) = self.soften(body, d)?;
            broken += b;
            if raised + b == 0 || largest <= SECANT_TOL {
                return Ok(broken);
            }
        }
        Err(Error::Instability {
            step: 0,
            message: format!(
                "equilibrium region: the secant iteration of softening bonds did not converge in \
                 {SECANT_MAX_ROUNDS} rounds"
            ),
        })
    }

    /// One secant round at boundary displacements `d`: the body written at the region's
    /// solution, every bond's largest stretch raised where it grew (bonds at s1 break), and
    /// when any did, G and S brought to the new secant stiffnesses by the secant terms (`SecantTerms`) on the last
    /// factor (docs/decisions.md "Softening bonds"). A fresh factorisation and condensation
    /// instead when a bond broke, past [`SECANT_RANK_MAX`] terms, and at the round that
    /// converges (no rise above [`SECANT_TOL`] × (s1 − s0)), so that the accepted state's G and S
    /// are those of the body's state: a restart refactorises the restored body to the same
    /// bits. Returns (bonds raised, bonds broken, the largest rise relative to s1 − s0).
    pub fn soften(&mut self, body: &mut PdBody, d: &[f64]) -> Result<(usize, usize, f64)> {
        self.d_now.copy_from_slice(d);
        self.write(body, d);
        if self.n_emb > 0 {
            // The embedded particles at N D too: the stretches are read from the body.
            for (p, rows) in self.emb_rows.iter().enumerate() {
                if !rows.is_empty() {
                    body.set_prescribed(p, self.embedded_u(p, d));
                }
            }
        }
        let (raised, broken, largest) = body.update_softening();
        let converged = raised + broken == 0 || largest <= SECANT_TOL;
        if raised + broken > 0 {
            self.stats.rounds += 1;
            self.stats.breaks += broken;
        }
        if converged {
            // The accepted state: G and S from a fresh factor of the body's secants (a function
            // of the body's state, as a restart rebuilds it), if they were not already.
            if raised + broken > 0 || self.terms.is_some() {
                self.refactor(body)?;
            }
        } else if broken > 0 || !self.secant_updates || !self.secant_terms(body)? {
            self.refactor(body)?;
        }
        Ok((raised, broken, largest))
    }

    /// End a softening solve that stopped before it converged (a level that ends at the
    /// through-crack): G and S from a fresh factor of the body's secants if they carry secant
    /// terms, so that the state is a function of the body's, as a restart rebuilds it (the
    /// converged rounds of [`CondensedRegion::soften`] do this already).
    pub fn settle(&mut self, body: &mut PdBody) -> Result<()> {
        if self.terms.is_some() {
            self.refactor(body)?;
        }
        Ok(())
    }

    /// Bring G and S to the body's secant stiffnesses by secant terms (`SecantTerms`) instead of a fresh
    /// factorisation (no bond broke since the factorisation). False when that is not possible
    /// (the bonds differ from the factor's, or more than [`SECANT_RANK_MAX`] terms): refactor.
    pub(super) fn secant_terms(&mut self, body: &PdBody) -> Result<bool> {
        let t0 = Instant::now();
        let lb = body.linear_bonds()?;
        let springs = self.solver.springs();
        let nc = self.n_cols;
        let mut t = self
            .terms
            .take()
            .unwrap_or_else(|| SecantTerms::new(springs.len(), self.s.clone()));
        // Δ of every spring against the factor's, in the order the factor read them.
        let mut fresh: Vec<(usize, f64)> = Vec::new();
        let mut idx = 0;
        for b in 0..lb.i.len() {
            if lb.status[b] != 1 || lb.stiffness[b] == 0.0 {
                continue;
            }
            let Some(sp) = springs.get(idx) else {
                self.terms = Some(t);
                return Ok(false);
            };
            if (sp.i, sp.j) != (lb.i[b], lb.j[b]) {
                self.terms = Some(t);
                return Ok(false);
            }
            let dk = lb.stiffness[b] - sp.k;
            match t.col[idx] {
                Some(c) => t.delta[c] = dk,
                None if dk != 0.0 => fresh.push((idx, dk)),
                None => {}
            }
            idx += 1;
        }
        if idx != springs.len() || t.delta.len() + fresh.len() > SECANT_RANK_MAX {
            self.terms = Some(t);
            return Ok(false);
        }
        // The new terms: c_f, W = K0_ff⁻¹ c_f (one multi-column solve), L0, H.
        let nf = self.g.len() / nc.max(1);
        let m0 = t.delta.len();
        let mut rhs = Mat::<f64>::zeros(nf, fresh.len());
        for (k, &(idx, dk)) in fresh.iter().enumerate() {
            let (cf, ell) = self.bond_seam(&springs[idx]);
            for &(r, f) in &cf {
                rhs[(r, k)] += f;
            }
            t.col[idx] = Some(m0 + k);
            t.delta.push(dk);
            t.cf.push(cf);
            t.l0.push(ell);
        }
        if !fresh.is_empty() {
            self.solver.solve_columns(&mut rhs);
            for k in 0..fresh.len() {
                t.w.push(rhs.col_as_slice(k).to_vec());
            }
        }
        let m = t.delta.len();
        t.h.resize_with(m, Vec::new);
        for a in 0..m {
            for b in t.h[a].len()..m {
                let v: f64 = t.cf[a].iter().map(|&(r, c)| c * t.w[b][r]).sum();
                t.h[a].push(v);
            }
        }
        // X = (I + Δ H)⁻¹ Δ L0 and S = S0 + L0ᵀ X in the symmetric form (`SecantTerms`):
        // M = I − D H D = L Lᵀ, Z = L⁻¹ D L0, S = S0 − Zᵀ Z.
        let keep_old = |t: &mut SecantTerms| {
            // Keep the old terms with their W rows (free_solution of the refactor reads them).
            t.w.truncate(t.scale.len());
        };
        if t.delta.iter().any(|&dk| dk.is_nan() || dk > 0.0) {
            keep_old(&mut t);
            self.terms = (!t.scale.is_empty()).then_some(t);
            return Ok(false);
        }
        let scale: Vec<f64> = t.delta.iter().map(|&dk| (-dk).sqrt()).collect();
        let mut cap = Mat::<f64>::zeros(m, m);
        for a in 0..m {
            for b in 0..=a {
                cap[(a, b)] = -scale[a] * t.h[a][b] * scale[b];
            }
            cap[(a, a)] += 1.0;
        }
        let Ok(llt) = cap.llt(Side::Lower) else {
            keep_old(&mut t);
            self.terms = (!t.scale.is_empty()).then_some(t);
            return Ok(false);
        };
        let chol = llt.L().to_owned();
        let mut z = Mat::<f64>::zeros(m, nc);
        for a in 0..m {
            for c in 0..nc {
                z[(a, c)] = scale[a] * t.l0[a][c];
            }
        }
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            chol.as_ref(),
            z.as_mut(),
            Par::Seq,
        );
        let ztz = z.transpose() * &z;
        if (0..nc).any(|a| (0..nc).any(|b| !ztz[(a, b)].is_finite())) {
            keep_old(&mut t);
            self.terms = (!t.scale.is_empty()).then_some(t);
            return Ok(false);
        }
        for a in 0..nc {
            for b in 0..nc {
                self.s[a * nc + b] = t.s0[a * nc + b] - ztz[(a, b)];
            }
        }
        (t.scale, t.chol, t.z) = (scale, chol, z);
        self.stats.updates += fresh.len();
        self.stats.update_seconds += t0.elapsed().as_secs_f64();
        self.terms = Some(t);
        Ok(true)
    }
}
