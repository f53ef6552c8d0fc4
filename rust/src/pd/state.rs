//! The mutable state of a body and its checkpoint layout (docs/physics.md §3, §5.4): the
//! displacements, ADR velocities and force history per particle, the ADR flags and the bonds
//! broken in the run ([`PdState`]); taking and restoring it, the adaptive start of a new
//! substructure, and the transfer of state from a body a grown substructure replaces.

use std::collections::HashMap;

use super::body::PdBody;
use super::kernel::{ALIVE, BROKEN, PRECUT};
use super::params::Role;
use crate::{Error, Result};

/// Full mutable state of a body, for checkpoints (particle order, densities in N/m³).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PdState {
    /// Displacements (m).
    pub displacements: Vec<[f64; 2]>,
    /// ADR velocities (pseudo-time, Δt = 1).
    pub velocities: Vec<[f64; 2]>,
    /// Internal force densities of the previous ADR update, F^{n−1}.
    pub previous_forces: Vec<[f64; 2]>,
    /// Internal force densities of the latest force pass.
    pub forces: Vec<[f64; 2]>,
    /// Whether the first ADR step has been taken since the last reset.
    pub started: bool,
    /// Last damping coefficient.
    pub damping: f64,
    /// Particle index pairs of the bonds broken in the run (not the pre-cuts).
    pub broken: Vec<[usize; 2]>,
    /// Softening bodies: particle index pairs of the intact bonds stretched past s0
    /// (docs/physics.md §1.7); empty for brittle ones.
    pub softened: Vec<[usize; 2]>,
    /// The largest stretch of each bond of `softened`, in the same order.
    pub max_stretch: Vec<f64>,
}

impl PdBody {
    /// Adaptive NSM start: u = f(x) on free particles, at rest, ADR history reset (docs/physics.md §5.4 step 5).
    pub fn initialize_free(&mut self, f: &dyn Fn([f64; 2]) -> [f64; 2]) {
        self.u_view.take();
        for p in 0..self.x.len() {
            let ij = self.pidx(p);
            if self.role[p] == Role::Free {
                let u = f(self.x[p]);
                Self::put(&mut self.u, ij, u);
            }
            Self::put(&mut self.adr.v, ij, [0.0; 2]);
            Self::put(&mut self.adr.fo, ij, [0.0; 2]);
        }
        self.adr.started = false;
        self.adr.damping = 0.0;
    }

    /// Growth/merge: copy u, ADR velocity and history of particles with equal keys from `old`, and
    /// break here every bond broken (or pre-cut) in `old`, matched by key pair. Call it after
    /// [`PdBody::initialize_free`] (which sets the new particles).
    pub fn transfer_state_from(&mut self, old: &PdBody) {
        let map: HashMap<[i64; 2], usize> =
            self.key.iter().enumerate().map(|(p, k)| (*k, p)).collect();
        let mut any = false;
        for (po, k) in old.key.iter().enumerate() {
            if let Some(&p) = map.get(k) {
                let (so, s) = (old.slot[po], self.slot[p]);
                let ij = self.idx(s);
                Self::put(&mut self.u, ij, old.get(&old.u, so));
                Self::put(&mut self.adr.v, ij, old.get(&old.adr.v, so));
                Self::put(&mut self.adr.fo, ij, old.get(&old.adr.fo, so));
                Self::put(&mut self.f, ij, old.get(&old.f, so));
                any = true;
            }
        }
        if any {
            self.adr.started = old.adr.started;
            self.adr.damping = old.adr.damping;
        }
        for (code, pairs) in [
            (BROKEN, old.pairs_with(BROKEN)),
            (PRECUT, old.pairs_with(PRECUT)),
        ] {
            for [a, b] in pairs {
                if let (Some(&p), Some(&q)) = (map.get(&old.key[a]), map.get(&old.key[b])) {
                    self.set_bond_status(p, q, code);
                }
            }
        }
        // The softening bonds' damage moves with them (docs/physics.md §1.7).
        for ([a, b], sm) in old.softened_bonds() {
            if let (Some(&p), Some(&q)) = (map.get(&old.key[a]), map.get(&old.key[b])) {
                self.set_max_stretch(p, q, sm);
            }
        }
        self.refresh_bcl();
        self.u_view.take();
        self.refresh_damage_all();
    }

    /// Full state for checkpoints.
    pub fn state_vectors(&self) -> PdState {
        let (softened, max_stretch) = self.softened_bonds().into_iter().unzip();
        PdState {
            softened,
            max_stretch,
            displacements: self.gather(&self.u),
            velocities: self.gather(&self.adr.v),
            previous_forces: self.gather(&self.adr.fo),
            forces: self.gather(&self.f),
            started: self.adr.started,
            damping: self.adr.damping,
            broken: self.pairs_with(BROKEN),
        }
    }

    /// Restore a state taken from this body (same particles and pre-cuts).
    pub fn restore_state(&mut self, s: &PdState) -> Result<()> {
        let np = self.x.len();
        if s.displacements.len() != np
            || s.velocities.len() != np
            || s.previous_forces.len() != np
            || s.forces.len() != np
        {
            return Err(Error::InvalidInput(format!(
                "PdBody: state has wrong lengths for {np} particles"
            )));
        }
        if s.softened.len() != s.max_stretch.len()
            || (self.smax.is_none() && !s.softened.is_empty())
            || s.max_stretch.iter().any(|v| !(v.is_finite() && *v > 0.0))
        {
            return Err(Error::InvalidInput(
                "PdBody: state's softened bonds do not fit this body (brittle, or lengths or \
                 stretches invalid)"
                    .into(),
            ));
        }
        if s.broken
            .iter()
            .chain(&s.softened)
            .any(|&[a, b]| a >= np || b >= np || self.find_bond(a, b).is_none())
        {
            return Err(Error::InvalidInput(
                "PdBody: state names a bond this body does not have".into(),
            ));
        }
        // Revive the run-broken bonds, then break the state's ones.
        let mut revive = Vec::new();
        self.for_each_bond(|k, bi, si, sj, b| {
            if b.status[bi] == BROKEN {
                revive.push((bi, b.bond_coefficients(k, si, sj)));
            }
        });
        for (bi, (cx, cy)) in revive {
            self.status[bi] = ALIVE;
            self.bc[bi] = cx;
            if let Some(v) = self.bcy.as_mut() {
                v[bi] = cy;
            }
        }
        self.refresh_bcl();
        self.n_broken = 0;
        if let Some(v) = self.smax.as_mut() {
            v.fill(0.0);
        }
        for &[a, b] in &s.broken {
            self.set_bond_status(a, b, BROKEN);
        }
        for (&[a, b], &sm) in s.softened.iter().zip(&s.max_stretch) {
            self.set_max_stretch(a, b, sm);
        }
        self.refresh_bcl();
        for p in 0..np {
            let ij = self.pidx(p);
            Self::put(&mut self.u, ij, s.displacements[p]);
            Self::put(&mut self.adr.v, ij, s.velocities[p]);
            Self::put(&mut self.adr.fo, ij, s.previous_forces[p]);
            Self::put(&mut self.f, ij, s.forces[p]);
        }
        self.adr.started = s.started;
        self.adr.damping = s.damping;
        self.refresh_damage_all();
        self.refresh_views();
        Ok(())
    }
}
