//! A fresh factorisation of a region, and the particles it detaches placed as rigid fragments
//! (docs/physics.md §5.7, the partition).

use std::time::Instant;

use super::partition::{DofClass, UnionFind};
use super::region::CondensedRegion;
use crate::pd::body::PdBody;
use crate::Result;

impl CondensedRegion {
    /// Factorise afresh from the body's bonds as they are now. Particles that detach here (their
    /// last path to a prescribed particle broke) leave the system with the displacement they
    /// had in the solution just before, made a rigid motion per fragment (a floating fragment
    /// carries no force; any rigid motion solves its equations), written into the body: it is
    /// theirs from now on, whatever the region solves later.
    pub(super) fn refactor(&mut self, body: &mut PdBody) -> Result<()> {
        let t0 = Instant::now();
        let old_class = self.solver.classes().to_vec();
        let u_old = self.free_solution(&self.d_now.clone());
        self.solver.refactor(body)?;
        self.stats.factor_seconds += t0.elapsed().as_secs_f64();
        let newly: Vec<usize> = self
            .solver
            .classes()
            .iter()
            .enumerate()
            .filter(|&(p, c)| *c == DofClass::Detached && matches!(old_class[p], DofClass::Free(_)))
            .map(|(p, _)| p)
            .collect();
        if !newly.is_empty() {
            self.place_detached(body, &newly, &old_class, &u_old);
        }
        self.condense(body.roles())
    }

    /// Give the particles `newly` (just detached) a rigid motion per fragment (connected by
    /// intact bonds among them), fitted to their displacements `u_old` (by old free rank).
    pub(super) fn place_detached(
        &self,
        body: &mut PdBody,
        newly: &[usize],
        old_class: &[DofClass],
        u_old: &[f64],
    ) {
        let x = body.positions().to_vec();
        let index: std::collections::HashMap<usize, usize> =
            newly.iter().enumerate().map(|(k, &p)| (p, k)).collect();
        let mut sets = UnionFind::new(newly.len());
        for sp in self.solver.springs() {
            if let (Some(&a), Some(&b)) = (index.get(&sp.i), index.get(&sp.j)) {
                sets.union(a, b);
            }
        }
        let mut groups: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for k in 0..newly.len() {
            let r = sets.root(k);
            groups.entry(r).or_default().push(newly[k]);
        }
        let u_of = |p: usize| match old_class[p] {
            DofClass::Free(r) => [u_old[2 * r], u_old[2 * r + 1]],
            _ => body.displacements()[p],
        };
        let mut out = Vec::new();
        for members in groups.values() {
            let m = members.len() as f64;
            let (mut xc, mut t) = ([0.0; 2], [0.0; 2]);
            for &p in members {
                let u = u_of(p);
                for c in 0..2 {
                    xc[c] += x[p][c] / m;
                    t[c] += u[c] / m;
                }
            }
            // Linearised rotation θ minimising Σ |u − t − θ ẑ × r|².
            let (mut num, mut den) = (0.0, 0.0);
            for &p in members {
                let (u, r) = (u_of(p), [x[p][0] - xc[0], x[p][1] - xc[1]]);
                num += r[0] * (u[1] - t[1]) - r[1] * (u[0] - t[0]);
                den += r[0] * r[0] + r[1] * r[1];
            }
            let th = if den > 0.0 { num / den } else { 0.0 };
            for &p in members {
                let r = [x[p][0] - xc[0], x[p][1] - xc[1]];
                out.push((p, [t[0] - th * r[1], t[1] + th * r[0]]));
            }
        }
        body.u_view.take();
        for (p, u) in out {
            let ij = body.pidx(p);
            PdBody::put(&mut body.u, ij, u);
        }
    }
}
