//! Held DOFs of free particles (docs/physics.md §5.11): a support or a prescribed displacement
//! acting on PD particles, one component at a time.
//!
//! A *held* DOF is a component of a free particle whose displacement is given (a roller holds
//! y and leaves x free; a displacement-controlled load point holds its direction). The
//! particle keeps its role (its bonds stay those of a free particle: breakable, surface
//! corrected), so a support or a load point can sit anywhere in a PD body, not only on the
//! fictitious layers of a clamped edge. The relaxation leaves a held DOF where it is put
//! (its ADR mask is 0, `adr`); the equilibrium solver gives it an identity row
//! ([`EquilibriumSolver`](super::EquilibriumSolver)), so that its value is exact. The force
//! that holds it is the reaction ([`PdBody::held_reactions`]).

use super::body::PdBody;
use super::params::Role;
use crate::{Error, Result};

/// Bit of the x component in a held mask.
pub const HOLD_X: u8 = 1;
/// Bit of the y component in a held mask.
pub const HOLD_Y: u8 = 2;

impl PdBody {
    /// Hold the components `mask` (bits [`HOLD_X`], [`HOLD_Y`]) of free particle `p` at the
    /// values of `u` for those components (the other components are left as they are), at rest.
    /// Holding adds to the components already held.
    pub fn hold(&mut self, p: usize, mask: u8, u: [f64; 2]) -> Result<()> {
        if p >= self.x.len() {
            return Err(Error::InvalidInput(format!(
                "PdBody: particle {p} out of range"
            )));
        }
        if self.role[p] != Role::Free {
            return Err(Error::InvalidInput(format!(
                "PdBody: particle {p} is not free; only a free particle's DOFs can be held"
            )));
        }
        if mask == 0 || mask > (HOLD_X | HOLD_Y) {
            return Err(Error::InvalidInput(format!(
                "PdBody: held mask {mask} is not a set of the components x (1) and y (2)"
            )));
        }
        self.held[p] |= mask;
        let (ix, iy) = self.pidx(p);
        for (c, i) in [(HOLD_X, ix), (HOLD_Y, iy)] {
            if mask & c != 0 {
                self.dof_free[i] = 0.0;
                self.adr.v[i] = 0.0;
            }
        }
        self.set_held(p, u)
    }

    /// Set the held components of particle `p` to the values of `u` (its other components are
    /// left as they are): the prescribed displacement of a step.
    pub fn set_held(&mut self, p: usize, u: [f64; 2]) -> Result<()> {
        let Some(&mask) = self.held.get(p) else {
            return Err(Error::InvalidInput(format!(
                "PdBody: particle {p} out of range"
            )));
        };
        if mask == 0 {
            return Err(Error::InvalidInput(format!(
                "PdBody: particle {p} has no held DOF"
            )));
        }
        if !(u[0].is_finite() && u[1].is_finite()) {
            return Err(Error::InvalidInput(format!(
                "PdBody: non-finite held displacement for particle {p}"
            )));
        }
        let (ix, iy) = self.pidx(p);
        if mask & HOLD_X != 0 {
            self.u[ix] = u[0];
        }
        if mask & HOLD_Y != 0 {
            self.u[iy] = u[1];
        }
        if let Some(view) = self.u_view.get_mut() {
            view[p] = [self.u[ix], self.u[iy]];
        }
        Ok(())
    }

    /// Set held component `c` (0: x, 1: y) of particle `p` to `v` (m): a master DOF's value
    /// on its held particles, every exchange (no gather of the body's field).
    pub fn set_held_component(&mut self, p: usize, c: usize, v: f64) -> Result<()> {
        if self.held.get(p).is_none_or(|&m| c > 1 || m & (1 << c) == 0) {
            return Err(Error::InvalidInput(format!(
                "PdBody: component {c} of particle {p} is not held"
            )));
        }
        if !v.is_finite() {
            return Err(Error::InvalidInput(format!(
                "PdBody: non-finite held displacement for particle {p}"
            )));
        }
        let i = self.fidx[p] + c * self.n;
        self.u[i] = v;
        if let Some(view) = self.u_view.get_mut() {
            view[p][c] = v;
        }
        Ok(())
    }

    /// The held mask of every particle (bit 0: x, bit 1: y; 0 for none).
    pub fn held(&self) -> &[u8] {
        &self.held
    }

    /// Whether any DOF of the body is held.
    pub fn has_held(&self) -> bool {
        self.held.iter().any(|&m| m != 0)
    }

    /// The force (N) that holds each particle's held components at the latest force pass:
    /// −(bond force + external force) on a held component, 0 on the others (docs/physics.md
    /// §5.11). In equilibrium with the rest of the body, it is the support's reaction.
    pub fn held_reactions(&self) -> Vec<[f64; 2]> {
        let ext = |i: usize| self.ext.as_ref().map_or(0.0, |e| e[i]);
        (0..self.x.len())
            .map(|p| {
                let m = self.held[p];
                if m == 0 {
                    return [0.0; 2];
                }
                let (ix, iy) = self.pidx(p);
                let r = |i: usize| -(self.f[i] + ext(i)) * self.vol;
                [
                    if m & HOLD_X != 0 { r(ix) } else { 0.0 },
                    if m & HOLD_Y != 0 { r(iy) } else { 0.0 },
                ]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pd::equilibrium::{linear_held_reactions, EquilibriumSolver};
    use crate::pd::equilibrium::{Columns, CondensedRegion};
    use crate::pd::particles::ParticleSet;
    use crate::pd::{BondLaw, Failure, PdParams};

    /// A 30 × 12 strip, its 3 left columns fixed; the particles of its right column (free).
    fn strip(params: &PdParams) -> (PdBody, Vec<usize>) {
        let mut set = ParticleSet::grid_block(30, 12, params.spacing, [0.0; 2]);
        for p in 0..set.x.len() {
            if set.key[p][0] < 3 {
                set.role[p] = Role::Fixed;
            }
        }
        let right = (0..set.x.len()).filter(|&p| set.key[p][0] == 29).collect();
        (PdBody::new(set, params, &[]).unwrap(), right)
    }

    fn unbreakable() -> PdParams {
        PdParams {
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(1.0)),
            ..PdParams::paper()
        }
    }

    /// The pull on the right column: x forces varying along it (N), and a small y force.
    fn pull(b: &PdBody, right: &[usize]) -> Vec<[f64; 2]> {
        let mut f = vec![[0.0; 2]; b.n_particles()];
        for (k, &p) in right.iter().enumerate() {
            f[p] = [1.0 + 0.3 * k as f64, 0.2];
        }
        f
    }

    fn rel(a: f64, b: f64, scale: f64) -> f64 {
        (a - b).abs() / scale
    }

    #[test]
    fn the_reaction_of_a_held_displacement_is_the_force_that_gives_it() {
        // Force control: the pull gives u. Displacement control: x of the right column held at
        // u_x (y left free, a roller), no x force: the same field, and the holding forces are
        // the pull's x forces (issue 14's consistency check for a PD body).
        let params = unbreakable();
        let (mut loaded, right) = strip(&params);
        let f = pull(&loaded, &right);
        loaded.set_external_forces(&f).unwrap();
        EquilibriumSolver::new(&loaded)
            .unwrap()
            .solve(&mut loaded)
            .unwrap();
        let u = loaded.displacements().to_vec();

        let (mut held, _) = strip(&params);
        let mut fy = vec![[0.0; 2]; held.n_particles()];
        for &p in &right {
            fy[p] = [0.0, f[p][1]];
            held.hold(p, HOLD_X, u[p]).unwrap();
        }
        held.set_external_forces(&fy).unwrap();
        let eq = EquilibriumSolver::new(&held).unwrap();
        eq.solve(&mut held).unwrap();
        let uh = held.displacements();
        let scale = u
            .iter()
            .map(|v| v[0].abs().max(v[1].abs()))
            .fold(0.0, f64::max);
        let du = (0..u.len())
            .flat_map(|p| (0..2).map(move |c| (p, c)))
            .map(|(p, c)| rel(u[p][c], uh[p][c], scale))
            .fold(0.0, f64::max);
        let r = linear_held_reactions(&held).unwrap();
        let fmax = f.iter().map(|v| v[0].abs()).fold(0.0, f64::max);
        let dr = right
            .iter()
            .map(|&p| rel(r[p][0], f[p][0], fmax))
            .fold(0.0, f64::max);
        eprintln!("held x: max |Δu|/max|u| = {du:.2e}, max |R − F|/max F = {dr:.2e}");
        assert!(du < 1e-9, "{du}");
        assert!(dr < 1e-6, "{dr}");
        // The held values are exact, and the roller's y moved (Poisson contraction, y force).
        for &p in &right {
            assert_eq!(uh[p][0], u[p][0]);
            assert!(uh[p][1].abs() > 1e-3 * scale);
            assert_eq!(r[p][1], 0.0);
        }
        // The residual of the free equations leaves the held components out.
        assert!(eq.residuals(&held).unwrap().linear < 1e-9);
    }

    #[test]
    fn relaxation_leaves_held_components_and_agrees_with_the_equilibrium_solver() {
        // ADR to a tight tolerance with the right column held in x at a small stretch: it
        // never moves a held component, and its field and holding forces agree with the
        // linearised solve to the size of the linearisation (strain ~1e-6).
        let params = unbreakable();
        let (mut adr, right) = strip(&params);
        let g = 1e-6 * 30.0 * params.spacing;
        for &p in &right {
            adr.hold(p, HOLD_X, [g, 0.0]).unwrap();
        }
        let mut lin = adr.clone();
        let st = adr.iterate_to_tolerance(1e-9, 500_000);
        assert!(st.iterations < 500_000, "ADR did not converge");
        EquilibriumSolver::new(&lin)
            .unwrap()
            .solve(&mut lin)
            .unwrap();
        let (ua, ul) = (adr.displacements(), lin.displacements());
        let du = (0..ua.len())
            .map(|p| (ua[p][0] - ul[p][0]).abs().max((ua[p][1] - ul[p][1]).abs()))
            .fold(0.0, f64::max)
            / g;
        let (ra, rl) = (adr.held_reactions(), linear_held_reactions(&lin).unwrap());
        let total = |r: &[[f64; 2]]| right.iter().map(|&p| r[p][0]).sum::<f64>();
        let dr = (total(&ra) - total(&rl)).abs() / total(&rl).abs();
        eprintln!(
            "ADR {} iterations: max |u_ADR − u_eq| / g = {du:.2e}, reaction {:.6e} vs {:.6e} N",
            st.iterations,
            total(&ra),
            total(&rl)
        );
        for &p in &right {
            assert_eq!(ua[p][0], g);
        }
        assert!(total(&rl) > 0.0);
        assert!(du < 1e-4, "{du}");
        assert!(dr < 1e-4, "{dr}");
    }

    #[test]
    fn a_held_column_of_a_region_and_its_rank_one_updates_match_a_fresh_solve() {
        // Full PD's displacement-controlled load: the right column's x moves with column 0.
        // G λ written into the body equals the direct solve with the held values set; after
        // bonds break by rank-1 updates, it equals a region factorised afresh.
        let params = PdParams {
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(2e-4)),
            ..PdParams::paper()
        };
        let (mut body, right) = strip(&params);
        for &p in &right {
            body.hold(p, HOLD_X, [0.0; 2]).unwrap();
        }
        let cols: Vec<(usize, usize, usize, f64)> = right.iter().map(|&p| (p, 0, 0, 1.0)).collect();
        let zero = vec![vec![[0.0; 2]; body.n_particles()]];
        let mut region = CondensedRegion::new(
            &mut body,
            Columns {
                held: cols.clone(),
                loads: zero.clone(),
                ..Columns::default()
            },
            &crate::pd::RegionLog::default(),
        )
        .unwrap();
        let g = 2.4e-4 * 27.0 * params.spacing;
        let mut direct = body.clone();
        for &p in &right {
            direct.set_held(p, [g, 0.0]).unwrap();
        }
        EquilibriumSolver::new(&direct)
            .unwrap()
            .solve(&mut direct)
            .unwrap();
        region.write(&mut body, &[g]);
        let scale = g;
        let diff = |a: &PdBody, b: &PdBody| {
            let (ua, ub) = (a.displacements(), b.displacements());
            (0..ua.len())
                .map(|p| (ua[p][0] - ub[p][0]).abs().max((ua[p][1] - ub[p][1]).abs()))
                .fold(0.0, f64::max)
                / scale
        };
        let d0 = diff(&body, &direct);
        for &p in &right {
            assert_eq!(body.displacements()[p][0], g);
        }
        // Break the most stretched bonds near the clamp (s0 = 2e-4, mean strain 2.4e-4).
        let rmax = region.max_ratio(&[g]);
        assert!(rmax > 1.0, "{rmax}");
        let broken = region.break_above(&mut body, &[g], 0.97 * rmax).unwrap();
        assert!(broken > 0);
        region.write(&mut body, &[g]);
        let mut fresh_body = body.clone();
        let fresh = CondensedRegion::new(
            &mut fresh_body,
            Columns {
                held: cols,
                loads: zero,
                ..Columns::default()
            },
            &crate::pd::RegionLog::default(),
        )
        .unwrap();
        fresh.write(&mut fresh_body, &[g]);
        let d1 = diff(&body, &fresh_body);
        eprintln!("held column: direct {d0:.2e}; {broken} rank-1 updates vs fresh {d1:.2e}");
        assert!(d0 < 1e-12, "{d0}");
        assert!(d1 < 1e-10, "{d1}");
        let (r1, r2) = (
            linear_held_reactions(&body).unwrap(),
            linear_held_reactions(&fresh_body).unwrap(),
        );
        let total = |r: &[[f64; 2]]| right.iter().map(|&p| r[p][0]).sum::<f64>();
        assert!((total(&r1) - total(&r2)).abs() < 1e-9 * total(&r2).abs());
    }

    #[test]
    fn holding_is_refused_for_bad_particles_and_masks() {
        let (mut b, right) = strip(&unbreakable());
        assert!(b.hold(0, HOLD_X, [0.0; 2]).is_err(), "a fixed particle");
        assert!(b.hold(right[0], 0, [0.0; 2]).is_err());
        assert!(b.hold(right[0], 4, [0.0; 2]).is_err());
        assert!(b.hold(usize::MAX, HOLD_X, [0.0; 2]).is_err());
        assert!(b.set_held(right[0], [1.0, 0.0]).is_err(), "not held yet");
        b.hold(right[0], HOLD_Y, [0.0, 1e-9]).unwrap();
        assert!(b.set_held(right[0], [0.0, f64::NAN]).is_err());
        assert!(
            b.set_held_component(right[0], 0, 1.0).is_err(),
            "x is not held"
        );
        b.set_held_component(right[0], 1, 2e-9).unwrap();
        assert_eq!(b.displacements()[right[0]][1], 2e-9);
        assert_eq!(b.held()[right[0]], HOLD_Y);
        assert!(b.has_held());
    }
}
