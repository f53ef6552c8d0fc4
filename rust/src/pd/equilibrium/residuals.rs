//! Residuals of the free particles' equations and the held reactions of the linearised bonds
//! (docs/physics.md §5.7, §5.11).

use super::factor::EquilibriumSolver;
use super::partition::read_bonds;
use crate::pd::body::PdBody;
use crate::pd::held::{HOLD_X, HOLD_Y};
use crate::pd::linear::Spring;
use crate::pd::params::Role;
use crate::Result;

/// Residuals of the free particles' equations at a displacement field (relative to the PD
/// body-force scale, issue 13 item 1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Residuals {
    /// max over free DOFs of |b| of the linearised bonds (+ external force), divided by `scale`.
    pub linear: f64,
    /// The same with the full nonlinear pair force k (1 − |ξ|/|ξ + η|)(ξ + η), bonds as they
    /// are (none is broken by the evaluation).
    pub nonlinear: f64,
    /// max over all DOFs of all particles of |b| of the linearised bonds (+ external), N/m³.
    pub scale: f64,
}

/// Forces (N) of the linearised bonds on every particle at displacements `u`.
pub(super) fn linear_forces(springs: &[Spring], u: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut f = vec![[0.0; 2]; u.len()];
    for s in springs {
        let e = s.n[0] * (u[s.j][0] - u[s.i][0]) + s.n[1] * (u[s.j][1] - u[s.i][1]);
        for c in 0..2 {
            f[s.i][c] += s.k * e * s.n[c];
            f[s.j][c] -= s.k * e * s.n[c];
        }
    }
    f
}

/// Forces (N) of the full nonlinear pair force of the same bonds at displacements `u`:
/// k (1 − |ξ|/|ξ + η|)(ξ + η) on `i`, the kernel's c (1/|ξ| − 1/|ξ + η|)(ξ + η) times V
/// with k = V c/|ξ| (docs/physics.md §1.1). No bond breaks.
pub(super) fn nonlinear_forces(springs: &[Spring], u: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut f = vec![[0.0; 2]; u.len()];
    for s in springs {
        let d = [
            s.n[0] * s.len + u[s.j][0] - u[s.i][0],
            s.n[1] * s.len + u[s.j][1] - u[s.i][1],
        ];
        let t = s.k * (1.0 - s.len / d[0].hypot(d[1]));
        for c in 0..2 {
            f[s.i][c] += t * d[c];
            f[s.j][c] -= t * d[c];
        }
    }
    f
}

/// Residuals of the free particles' equilibrium at the body's displacements (issue 13 item 1,
/// docs/physics.md §5.7): the largest |b| (N/m³) of a free DOF, of the linearised bonds and of the
/// full nonlinear pair force, relative to the largest |b| of the linearised bonds over every DOF
/// of the body (the PD body-force scale of `iterate_to_tolerance`). External forces count; the
/// bonds are the body's as they are now. The weak spring is not part of these equations. Any
/// body, whatever its solver: under ADR it measures how far the body is from equilibrium.
pub fn residuals(body: &PdBody) -> Result<Residuals> {
    let u = body.displacements();
    let (springs, ..) = read_bonds(body, &[])?;
    let mut lin = linear_forces(&springs, u);
    let mut nl = nonlinear_forces(&springs, u);
    if let Some(ext) = external_forces(body) {
        for p in 0..u.len() {
            for c in 0..2 {
                lin[p][c] += ext[p][c];
                nl[p][c] += ext[p][c];
            }
        }
    }
    let amax = |v: &[f64; 2]| v[0].abs().max(v[1].abs());
    let scale = lin.iter().map(amax).fold(0.0, f64::max);
    let (mut rl, mut rn) = (0.0f64, 0.0f64);
    // A held component's force is its reaction, not a residual (docs/physics.md §5.11).
    let unheld = |v: &[f64; 2], m: u8| -> f64 {
        let x = if m & HOLD_X == 0 { v[0].abs() } else { 0.0 };
        let y = if m & HOLD_Y == 0 { v[1].abs() } else { 0.0 };
        x.max(y)
    };
    let held = body.held();
    for (p, role) in body.roles().iter().enumerate() {
        if *role == Role::Free {
            rl = rl.max(unheld(&lin[p], held[p]));
            rn = rn.max(unheld(&nl[p], held[p]));
        }
    }
    let rel = |r: f64| {
        if scale > 0.0 {
            r / scale
        } else if r == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    };
    Ok(Residuals {
        linear: rel(rl),
        nonlinear: rel(rn),
        scale: scale / body.vol,
    })
}

/// The force (N) that holds each particle's held components at the body's displacements, of
/// its linearised intact bonds: −(bond force + external force) on a held component, 0
/// elsewhere (docs/physics.md §5.11). At the solution of the equilibrium solver these are the
/// supports' and load points' reactions (the relaxation's own are
/// [`PdBody::held_reactions`], from its latest force pass).
pub fn linear_held_reactions(body: &PdBody) -> Result<Vec<[f64; 2]>> {
    let (springs, ..) = read_bonds(body, &[])?;
    let mut f = linear_forces(&springs, body.displacements());
    if let Some(ext) = external_forces(body) {
        for (fp, e) in f.iter_mut().zip(&ext) {
            fp[0] += e[0];
            fp[1] += e[1];
        }
    }
    let held = body.held();
    Ok(f.iter()
        .zip(held)
        .map(|(fp, &m)| {
            let r = |c: usize| if m & (1 << c) != 0 { -fp[c] } else { 0.0 };
            [r(0), r(1)]
        })
        .collect())
}

/// External forces (N) per particle, if the body has any.
pub(super) fn external_forces(body: &PdBody) -> Option<Vec<[f64; 2]>> {
    body.ext.as_ref().map(|e| {
        body.gather(e)
            .into_iter()
            .map(|v| [v[0] * body.vol, v[1] * body.vol])
            .collect()
    })
}

impl EquilibriumSolver {
    /// Residuals of the free particles' equilibrium at the body's displacements ([`residuals`]).
    pub fn residuals(&self, body: &PdBody) -> Result<Residuals> {
        self.check_body(body)?;
        residuals(body)
    }
}
