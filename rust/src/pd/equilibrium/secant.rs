//! Softening bonds at equilibrium (docs/physics.md §1.7): the secant iteration of a region and
//! its low-rank secant (block Woodbury) terms between factorisations.

use std::time::Instant;

use faer::{Mat, Par, Side};

use super::region::{CondensedRegion, RegionLog, SecantTerms};
use crate::pd::body::PdBody;
use crate::{Error, Result};

/// Secant iteration of softening bonds (docs/physics.md §1.7): converged when no bond's largest
/// stretch rises by more than this × (s1 − s0). 1e-5 (docs/decisions.md "The secant
/// tolerance"): against 1e-6, the mixed-mode beam's concrete peak moves by +0.06 % (2.5 mm) and
/// +0.08 % (1.25 mm) in 40-45 % fewer rounds.
pub const SECANT_TOL: f64 = 1e-5;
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
    /// factor (docs/decisions.md "Softening bonds"), the round that converges (no rise above
    /// [`SECANT_TOL`] × (s1 − s0)) included: the terms stay for the next solve, and a restart
    /// replays them from the log (`RegionLog`) to the same bits. A fresh factorisation and
    /// condensation instead when a bond broke or past [`SECANT_RANK_MAX`] terms. Returns
    /// (bonds raised, bonds broken, the largest rise relative to s1 − s0).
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
        if raised + broken > 0 {
            self.stats.rounds += 1;
            self.stats.breaks += broken;
        }
        // G and S brought to the body's new secants, the accepted state of a converged round
        // included: its terms stay for the next solve (a restart replays them from the log,
        // `RegionLog`), so a level costs no factorisation unless a bond broke or the terms
        // outgrew their cap.
        if broken > 0 || (raised > 0 && (!self.secant_updates || !self.secant_terms(body)?)) {
            self.refactor(body)?;
        }
        Ok((raised, broken, largest))
    }

    /// End a softening solve that stopped before it converged (a level that ends at the
    /// through-crack). Every round of [`CondensedRegion::soften`] leaves G and S at the body's
    /// secants (by terms or a fresh factor), and a restart replays the terms from the log, so
    /// there is nothing left to do: kept as the scheme's named step.
    pub fn settle(&mut self, _body: &mut PdBody) -> Result<()> {
        Ok(())
    }

    /// The factor's stiffness of every bond of a restart log's secant terms, checked
    /// ([`RegionLog`]).
    pub(super) fn factor_stiffnesses(log: &RegionLog) -> Result<Vec<([usize; 2], f64)>> {
        let n: usize = log.secant_batches.iter().sum();
        if log.secant_k.len() != log.secant.len() || n != log.secant.len() {
            return Err(Error::InvalidInput(format!(
                "equilibrium restart log: {} secant bonds, {} stiffnesses and batches of {n}",
                log.secant.len(),
                log.secant_k.len()
            )));
        }
        if let Some(k) = log.secant_k.iter().find(|k| !(k.is_finite() && **k >= 0.0)) {
            return Err(Error::InvalidInput(format!(
                "equilibrium restart log: a secant bond's factor stiffness {k} is not a number >= 0"
            )));
        }
        Ok(log
            .secant
            .iter()
            .copied()
            .zip(log.secant_k.iter().copied())
            .collect())
    }

    /// Replay a restart log's secant terms on the fresh factor of [`CondensedRegion::new`]
    /// (module docs of `region`, "Restart"): their W columns in the run's batches, then G and S
    /// at the restored body's secants, bit for bit those of the run that wrote the log.
    pub(super) fn replay_secant(&mut self, body: &PdBody, log: &RegionLog) -> Result<()> {
        if log.secant.is_empty() {
            return Ok(());
        }
        let at: std::collections::HashMap<(usize, usize), usize> = self
            .solver
            .springs()
            .iter()
            .enumerate()
            .map(|(n, s)| ((s.i, s.j), n))
            .collect();
        let mut t = SecantTerms::new(self.solver.springs().len(), self.s.clone());
        let mut next = 0;
        for &b in &log.secant_batches {
            let mut batch = Vec::with_capacity(b);
            for &[i, j] in &log.secant[next..next + b] {
                let Some(&idx) = at.get(&(i, j)) else {
                    return Err(Error::InvalidInput(format!(
                        "equilibrium restart log: ({i}, {j}) is not an intact bond of the region"
                    )));
                };
                batch.push(idx);
            }
            next += b;
            self.add_terms(&mut t, &batch);
            t.batches.push(b);
        }
        self.terms = Some(t);
        if !self.secant_terms_at(body, false)? {
            return Err(Error::InvalidInput(
                "equilibrium restart log: the secant terms do not fit the restored body".into(),
            ));
        }
        Ok(())
    }

    /// New terms for the factor's springs `batch` (indices, in order): their elongation
    /// vectors, W = K0_ff⁻¹ C_f in one multi-column solve, L0's rows (Δ is set by the caller).
    fn add_terms(&self, t: &mut SecantTerms, batch: &[usize]) {
        if batch.is_empty() {
            return;
        }
        let springs = self.solver.springs();
        let nf = self.g.len() / self.n_cols.max(1);
        let m0 = t.idx.len();
        let mut rhs = Mat::<f64>::zeros(nf, batch.len());
        for (k, &idx) in batch.iter().enumerate() {
            let (cf, ell) = self.bond_seam(&springs[idx]);
            for &(r, f) in &cf {
                rhs[(r, k)] += f;
            }
            t.col[idx] = Some(m0 + k);
            t.idx.push(idx);
            t.delta.push(0.0);
            t.cf.push(cf);
            t.l0.push(ell);
        }
        self.solver.solve_columns(&mut rhs);
        for k in 0..batch.len() {
            t.w.push(rhs.col_as_slice(k).to_vec());
        }
    }

    /// Bring G and S to the body's secant stiffnesses by secant terms (`SecantTerms`) instead of a fresh
    /// factorisation (no bond broke since the factorisation). False when that is not possible
    /// (the bonds differ from the factor's, or more than [`SECANT_RANK_MAX`] terms): refactor.
    pub(super) fn secant_terms(&mut self, body: &PdBody) -> Result<bool> {
        self.secant_terms_at(body, true)
    }

    /// [`CondensedRegion::secant_terms`]; with `allow_fresh` false (a restart's replay) a bond
    /// whose secant differs from the factor's without a term is refused (false).
    fn secant_terms_at(&mut self, body: &PdBody, allow_fresh: bool) -> Result<bool> {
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
        if idx != springs.len()
            || t.delta.len() + fresh.len() > SECANT_RANK_MAX
            || (!allow_fresh && !fresh.is_empty())
        {
            self.terms = Some(t);
            return Ok(false);
        }
        // The new terms: c_f, W = K0_ff⁻¹ c_f (one multi-column solve), L0, H.
        let m0 = t.delta.len();
        let batch: Vec<usize> = fresh.iter().map(|&(idx, _)| idx).collect();
        self.add_terms(&mut t, &batch);
        for (k, &(_, dk)) in fresh.iter().enumerate() {
            t.delta[m0 + k] = dk;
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
        if !fresh.is_empty() {
            t.batches.push(fresh.len());
        }
        self.stats.updates += fresh.len();
        self.stats.update_seconds += t0.elapsed().as_secs_f64();
        self.terms = Some(t);
        Ok(true)
    }
}
