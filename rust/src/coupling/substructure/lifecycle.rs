//! The life cycle of a substructure's solver (docs/physics.md §5.7): the switch from ADR to the
//! equilibrium region, the body that lags the region's solution until it is read, and the
//! levels of the quasi-static scheme.

use super::solver::SubSolver;
use super::Substructure;
use crate::pd::{Columns, CondensedRegion, PdBody, RegionLog};
use crate::Result;

impl Substructure {
    /// Switch this substructure to the equilibrium solver: factorise and condense its body on
    /// its master nodes (docs/physics.md §5.7). With `log` (a restart), the factor is the one the
    /// run had before the logged bonds broke, and they are replayed ([`CondensedRegion::new`]).
    pub(crate) fn make_equilibrium(&mut self, log: Option<&RegionLog>) -> Result<()> {
        let emb = &self.embedding;
        let mut basis = Vec::with_capacity(emb.node.len());
        for r in 0..emb.rows() {
            for k in emb.offsets[r]..emb.offsets[r + 1] {
                basis.push((emb.particle[r], emb.slot[k], emb.weight[k]));
            }
        }
        let n = self.nodes.len();
        let held: Vec<(usize, usize, usize, f64)> = self
            .held
            .iter()
            .map(|&(p, c, slot)| (p, c, 2 * slot + c, 1.0))
            .collect();
        let loads = self.loads.iter().map(|l| l.force.clone()).collect();
        let region = CondensedRegion::new(
            &mut self.body,
            Columns {
                n_nodes: n,
                basis,
                held,
                loads,
            },
            log.unwrap_or(&RegionLog::default()),
        )?;
        // A fresh region's body holds its starting field (e.g. the master's, adaptive NSM), not
        // the equilibrium: the next sync writes it. A restored body holds the run's solution.
        self.solver = SubSolver::Equilibrium {
            region: Box::new(region),
            lagging: log.is_none(),
        };
        Ok(())
    }

    /// Switch this substructure to the equilibrium solver with a region built by the caller
    /// (full PD in the quasi-static scheme, docs/physics.md §5.7); whether the body lags is
    /// kept.
    pub(crate) fn set_region(&mut self, region: CondensedRegion) {
        let lagging = self.solver.is_lagging();
        self.solver = SubSolver::Equilibrium {
            region: Box::new(region),
            lagging,
        };
    }

    /// Switch this substructure back to ADR, dropping its region (before it is equipped
    /// again, e.g. on a restart); whether the body lags is kept.
    pub(crate) fn drop_region(&mut self) {
        let lagging = self.solver.is_lagging();
        self.solver = SubSolver::Adr { lagging };
    }

    /// Write the region's equilibrium solution at `d` (the master displacements of the last
    /// exchange) into the body, so that its displacements can be read (outputs, checkpoints,
    /// state transfer). A no-op when nothing changed; under ADR only the embedded particles and
    /// held components are written.
    pub(crate) fn sync(&mut self, d: &[f64]) {
        if !self.solver.is_lagging() {
            return;
        }
        self.prescribe_embedded(d);
        let cols = self.columns(d);
        if let Some(region) = self.solver.region() {
            region.write(&mut self.body, &cols);
        }
        self.solver.set_lagging(false);
    }

    /// The body no longer matches the master displacements (a quasi-static level moved them):
    /// the next [`Substructure::sync`] writes it.
    pub(crate) fn mark_dirty(&mut self) {
        self.solver.lag();
    }

    /// Quasi-static scheme: the largest s/s0 of this substructure's bonds at the master
    /// displacements `d` (−∞ without a region).
    pub(crate) fn level_ratio(&self, d: &[f64]) -> f64 {
        self.solver
            .region()
            .map_or(f64::NEG_INFINITY, |r| r.max_ratio(&self.columns(d)))
    }

    /// Quasi-static scheme, self-sized levels: the stretches of the region's bonds at the
    /// body's displacements, the level's start ([`CondensedRegion::body_stretches`]).
    pub(crate) fn level_start_stretches(&self) -> Option<Vec<f64>> {
        self.solver.region().map(|r| r.body_stretches(&self.body))
    }

    /// Quasi-static scheme, self-sized levels: (α, rise) of this substructure's bonds from
    /// `start` to the master displacements `d` ([`CondensedRegion::reach`]).
    pub(crate) fn level_reach(&self, start: &[f64], d: &[f64]) -> (f64, f64) {
        self.solver
            .region()
            .map_or((f64::INFINITY, 0.0), |r| r.reach(start, &self.columns(d)))
    }

    /// Quasi-static scheme: break this substructure's bonds with s/s0 ≥ max(1, `cut`) at `d`.
    pub(crate) fn level_break(&mut self, d: &[f64], cut: f64) -> Result<usize> {
        let cols = self.columns(d);
        let Some(region) = self.solver.region_mut() else {
            return Ok(0);
        };
        let n = region.break_above(&mut self.body, &cols, cut)?;
        self.newly_broken = n;
        self.solver.lag();
        Ok(n)
    }

    /// Quasi-static scheme with softening bonds: one secant round of this substructure at `d`
    /// ([`CondensedRegion::soften`]): (bonds raised, bonds broken, the largest rise).
    pub(crate) fn level_soften(&mut self, d: &[f64]) -> Result<(usize, usize, f64)> {
        let cols = self.columns(d);
        let Some(region) = self.solver.region_mut() else {
            return Ok((0, 0, 0.0));
        };
        let out = region.soften(&mut self.body, &cols)?;
        self.newly_broken = out.1;
        self.solver.lag();
        Ok(out)
    }

    /// Quasi-static scheme with softening bonds, a level that ends before its secant rounds
    /// converged: the region settled on a fresh factor ([`CondensedRegion::settle`]).
    pub(crate) fn level_settle(&mut self) -> Result<()> {
        match self.solver.region_mut() {
            Some(region) => region.settle(&mut self.body),
            None => Ok(()),
        }
    }

    /// The body and the region, borrowed together.
    pub(crate) fn body_and_region(&mut self) -> (&mut PdBody, Option<&mut CondensedRegion>) {
        (&mut self.body, self.solver.region_mut())
    }

    /// The region of the equilibrium solver, if this substructure uses it.
    pub fn region(&self) -> Option<&CondensedRegion> {
        self.solver.region()
    }
}
