//! The condensation of a factorised body on boundary columns: G and S (docs/physics.md §5.7),
//! with held components tied to the columns (§5.11).

use faer::Mat;

use super::factor::EquilibriumSolver;
use super::partition::DofClass;
use crate::{Error, Result};

/// A PD substructure condensed on a set of boundary columns (docs/physics.md §5.7):
/// u_f = G D_b, and the bond forces f_e on the embedded particles, summed on the columns, are
/// Nᵀ f_e = −S D_b.
#[derive(Debug, Clone)]
pub struct Superelement {
    /// G = −K_ff⁻¹ K_fe N, n_free_dofs × n_cols.
    pub(super) g: Mat<f64>,
    /// S = Nᵀ (K_ee + K_ef G) N, n_cols × n_cols (not symmetrised).
    pub(super) s: Mat<f64>,
}

impl EquilibriumSolver {
    /// The right-hand sides of held values given per column (docs/physics.md §5.11): `entries`
    /// (particle, component, column, weight) say that held component (p, c) moves by w per unit
    /// of the column. Rows of unknowns: −K_fh P_h; rows of held DOFs: P_h (their identity rows),
    /// so that K_ff⁻¹ of it is the response to the columns (n_free_dofs × n_cols).
    pub(super) fn held_columns(
        &self,
        n_cols: usize,
        entries: &[(usize, usize, usize, f64)],
    ) -> Result<Mat<f64>> {
        let np = self.class.len();
        let mut v = vec![Vec::<(usize, usize, f64)>::new(); np];
        for &(p, c, col, w) in entries {
            if p >= np || c > 1 || col >= n_cols || !w.is_finite() {
                return Err(Error::InvalidInput(format!(
                    "equilibrium solver: held entry ({p}, {c}, {col}, {w}) outside {np} particles x {n_cols} columns or not finite"
                )));
            }
            if !self.is_held(p, c) || !matches!(self.class[p], DofClass::Free(_)) {
                return Err(Error::InvalidInput(format!(
                    "equilibrium solver: component {c} of particle {p} is not held"
                )));
            }
            v[p].push((c, col, w));
        }
        let mut b = Mat::<f64>::zeros(2 * self.free.len(), n_cols);
        for s in &self.springs {
            let bl = s.block();
            for (a, q) in [(s.i, s.j), (s.j, s.i)] {
                let DofClass::Free(r) = self.class[a] else {
                    continue;
                };
                for c in (0..2).filter(|&c| !self.is_held(a, c)) {
                    // −K_aq v_q (K_aq = −B) and −K_aa v_a (K_aa ∋ +B).
                    for &(k, col, w) in &v[q] {
                        b[(2 * r + c, col)] += bl[c][k] * w;
                    }
                    for &(k, col, w) in &v[a] {
                        b[(2 * r + c, col)] -= bl[c][k] * w;
                    }
                }
            }
        }
        for (p, list) in v.iter().enumerate() {
            if let DofClass::Free(r) = self.class[p] {
                for &(c, col, w) in list {
                    b[(2 * r + c, col)] += w;
                }
            }
        }
        Ok(b)
    }

    /// Condense on `n_cols` boundary columns: the embedding N as entries (row, column, value)
    /// with row = 2·(embedded rank) + component (duplicates add), the fixed particles at rest.
    /// Returns G = −K_ff⁻¹ K_fe N and S = Nᵀ (K_ee + K_ef G) N (docs/physics.md §5.7).
    ///
    /// `held` (particle, component, column, value per unit of the column) ties held components
    /// to the columns too (docs/physics.md §5.11: a support or a load point of the master on PD
    /// particles); held components without an entry stay at rest. Then, with P the basis of
    /// every prescribed DOF (embedded and held) and U = [G; P] the response per column,
    /// S = Pᵀ K U: the embedded rows as above plus their coupling to the held components, and
    /// the held rows Σ w (K U)_h.
    pub fn condense(
        &self,
        n_cols: usize,
        basis: &[(usize, usize, f64)],
        held: &[(usize, usize, usize, f64)],
    ) -> Result<Superelement> {
        let ne = 2 * self.embedded.len();
        let mut rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); ne];
        for &(r, c, v) in basis {
            if r >= ne || c >= n_cols || !v.is_finite() {
                return Err(Error::InvalidInput(format!(
                    "equilibrium solver: basis entry ({r}, {c}, {v}) outside {ne} x {n_cols} or not finite"
                )));
            }
            rows[r].push((c, v));
        }
        let nf = 2 * self.free.len();
        // K_fe N (n_f × m) and K_ee N (n_e × m), bond by bond.
        let mut kfen = Mat::<f64>::zeros(nf, n_cols);
        let mut keen = Mat::<f64>::zeros(ne, n_cols);
        for s in &self.springs {
            let bl = s.block();
            for (a, q) in [(s.i, s.j), (s.j, s.i)] {
                let DofClass::Embedded(eq) = self.class[q] else {
                    continue;
                };
                // Row block of a: K_aq = −B on the embedded end q; K_qq += B (once, from q's side).
                match self.class[a] {
                    DofClass::Free(r) => {
                        // A held component (at rest here) keeps its identity row.
                        for rc in (0..2).filter(|&rc| !self.is_held(a, rc)) {
                            for cc in 0..2 {
                                for &(col, w) in &rows[2 * eq + cc] {
                                    kfen[(2 * r + rc, col)] -= bl[rc][cc] * w;
                                }
                            }
                        }
                    }
                    DofClass::Embedded(ea) => {
                        for rc in 0..2 {
                            for cc in 0..2 {
                                for &(col, w) in &rows[2 * eq + cc] {
                                    keen[(2 * ea + rc, col)] -= bl[rc][cc] * w;
                                }
                            }
                        }
                    }
                    _ => {}
                }
                for rc in 0..2 {
                    for cc in 0..2 {
                        for &(col, w) in &rows[2 * eq + cc] {
                            keen[(2 * eq + rc, col)] += bl[rc][cc] * w;
                        }
                    }
                }
            }
        }
        let mut g = kfen.clone();
        if !held.is_empty() {
            // Rows of unknowns: K_fh P_h more; held rows: −P_h (so that G_h = P_h).
            let hb = self.held_columns(n_cols, held)?;
            for c in 0..n_cols {
                for (x, &y) in g.col_as_slice_mut(c).iter_mut().zip(hb.col_as_slice(c)) {
                    *x -= y;
                }
            }
        }
        self.solve_in_place(&mut g);
        for c in 0..n_cols {
            for v in g.col_as_slice_mut(c) {
                *v = -*v;
            }
        }
        // S = Nᵀ K_ee N + (K_fe N)ᵀ G.
        let mut s = kfen.as_ref().transpose() * g.as_ref();
        for (r, row) in rows.iter().enumerate() {
            for &(a, w) in row {
                for b in 0..n_cols {
                    s[(a, b)] += w * keen[(r, b)];
                }
            }
        }
        if !held.is_empty() {
            self.add_held_stiffness(&mut s, &rows, &g, held);
        }
        Ok(Superelement { g, s })
    }

    /// The held components' part of S = Pᵀ K U (`condense`): the embedded rows' coupling to the
    /// held components, Nᵀ K_eh P_h, and the held rows, P_hᵀ (K U)_h, bond by bond, with U the
    /// response per column (G on free particles, held rows included; N on embedded ones).
    pub(super) fn add_held_stiffness(
        &self,
        s: &mut Mat<f64>,
        emb_rows: &[Vec<(usize, f64)>],
        g: &Mat<f64>,
        held: &[(usize, usize, usize, f64)],
    ) {
        let n_cols = s.ncols();
        let np = self.class.len();
        let mut hrow = vec![Vec::<(usize, usize, f64)>::new(); np];
        for &(p, c, col, w) in held {
            hrow[p].push((c, col, w));
        }
        // U row of component c of particle p.
        let u_row = |p: usize, c: usize, out: &mut [f64]| {
            out.iter_mut().for_each(|x| *x = 0.0);
            match self.class[p] {
                DofClass::Free(r) => {
                    for (b, x) in out.iter_mut().enumerate() {
                        *x = g[(2 * r + c, b)];
                    }
                }
                DofClass::Embedded(e) => {
                    for &(col, w) in &emb_rows[2 * e + c] {
                        out[col] += w;
                    }
                }
                _ => {}
            }
        };
        let (mut ua, mut uq) = (vec![0.0; n_cols], vec![0.0; n_cols]);
        for sp in &self.springs {
            let bl = sp.block();
            for (a, q) in [(sp.i, sp.j), (sp.j, sp.i)] {
                // Held rows of a: w · Σ_k B[c][k] (U_a,k − U_q,k).
                for &(c, col, w) in &hrow[a] {
                    for k in 0..2 {
                        u_row(a, k, &mut ua);
                        u_row(q, k, &mut uq);
                        for b in 0..n_cols {
                            s[(col, b)] += w * bl[c][k] * (ua[b] - uq[b]);
                        }
                    }
                }
                // Embedded rows of a coupled to q's held components: K_(a,c),(q,k) = −B[c][k].
                if let DofClass::Embedded(e) = self.class[a] {
                    for &(k, hcol, hw) in &hrow[q] {
                        for c in 0..2 {
                            for &(col, w) in &emb_rows[2 * e + c] {
                                s[(col, hcol)] -= w * bl[c][k] * hw;
                            }
                        }
                    }
                }
            }
        }
    }
}
