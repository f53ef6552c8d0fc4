//! Test helpers shared by the unit tests of the body's files: a small displaced body and the
//! force densities by a direct double loop over the bonds.

use super::body::PdBody;
use super::kernel::ALIVE;
use super::params::{PdParams, Role};
use super::particles::ParticleSet;

/// Body of nx × ny particles with the outer `collar` columns non-free, prescribed (or free
/// and displaced) by a smooth field with stretches around ±1e-4.
pub(super) fn body(nx: usize, ny: usize, collar: usize, params: &PdParams) -> PdBody {
    let mut set = ParticleSet::grid_block(nx, ny, params.spacing, [0.0; 2]);
    for p in 0..set.x.len() {
        if (set.key[p][0] as usize) < collar || set.key[p][0] as usize >= nx - collar {
            set.role[p] = Role::Embedded;
        }
    }
    let mut b = PdBody::new(set, params, &[]).unwrap();
    let field = |x: [f64; 2]| {
        [
            1e-4 * x[0] + 3e-7 * (x[1] * 913.0).sin(),
            -4e-5 * x[1] + 2e-7 * (x[0] * 577.0).cos(),
        ]
    };
    b.initialize_free(&field);
    for p in 0..b.n_particles() {
        if b.roles()[p] != Role::Free {
            b.set_prescribed(p, field(b.positions()[p]));
        }
    }
    b
}

/// nx × ny free particles inside a collar of `c` layers on all four sides: the left layers
/// fixed, the others embedded (corners included).
pub(super) fn collared(nx: usize, ny: usize, c: usize, params: &PdParams) -> PdBody {
    let mut set = ParticleSet::grid_block(nx + 2 * c, ny + 2 * c, params.spacing, [0.0; 2]);
    for p in 0..set.x.len() {
        let [i, j] = set.key[p];
        let (i, j) = (i as usize, j as usize);
        if i < c {
            set.role[p] = Role::Fixed;
        } else if i >= nx + c || j < c || j >= ny + c {
            set.role[p] = Role::Embedded;
        }
    }
    PdBody::new(set, params, &[]).unwrap()
}

/// The bilinear embedding of `body`'s embedded particles on the four corners of its
/// bounding box (slots 0–3 counter-clockwise from the lower left): entries (particle, slot, w).
pub(super) fn corner_basis(body: &PdBody) -> Vec<(usize, usize, f64)> {
    let x = body.positions();
    let (lo, hi) = x
        .iter()
        .fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), p| {
            (
                [lo[0].min(p[0]), lo[1].min(p[1])],
                [hi[0].max(p[0]), hi[1].max(p[1])],
            )
        });
    let mut basis = Vec::new();
    for p in 0..body.n_particles() {
        if body.roles()[p] == Role::Embedded {
            let s = (x[p][0] - lo[0]) / (hi[0] - lo[0]);
            let t = (x[p][1] - lo[1]) / (hi[1] - lo[1]);
            for (slot, w) in [(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t]
                .into_iter()
                .enumerate()
            {
                basis.push((p, slot, w));
            }
        }
    }
    basis
}

/// Prescribe every embedded particle of `body` at u = Σ w D_slot over its `basis` entries.
/// The bond forces on the embedded particles of `body`'s solution (`eq`'s reaction) summed by
/// the embedding `basis` onto its `n_cols` node columns (Nᵀ f, the force of the region on its
/// nodes).
pub(super) fn embedded_nodal_forces(
    eq: &super::equilibrium::EquilibriumSolver,
    body: &PdBody,
    basis: &[(usize, usize, f64)],
    n_cols: usize,
) -> Vec<f64> {
    let mut f = vec![0.0; n_cols];
    let fe = eq.reaction(body).unwrap();
    for (k, &p) in eq.embedded_particles().iter().enumerate() {
        for &(q, slot, w) in basis {
            if q == p {
                f[2 * slot] += w * fe[k][0];
                f[2 * slot + 1] += w * fe[k][1];
            }
        }
    }
    f
}

pub(super) fn prescribe_basis(body: &mut PdBody, basis: &[(usize, usize, f64)], d: &[f64]) {
    for p in 0..body.n_particles() {
        if body.roles()[p] == Role::Embedded {
            let mut u = [0.0; 2];
            for &(q, slot, w) in basis {
                if q == p {
                    u[0] += w * d[2 * slot];
                    u[1] += w * d[2 * slot + 1];
                }
            }
            body.set_prescribed(p, u);
        }
    }
}

/// Force densities by a direct double loop over particle pairs (docs/physics.md §1.1 with the
/// body's own coefficients): f = c (1/L − 1/l) d on intact bonds.
fn brute_forces(b: &PdBody) -> Vec<[f64; 2]> {
    let mut f = vec![[0.0; 2]; b.n_particles()];
    let u = b.displacements().to_vec();
    b.for_each_bond(|k, bi, si, sj, b| {
        if b.status[bi] != ALIVE {
            return;
        }
        let (p, q) = (b.pslot[si] as usize, b.pslot[sj] as usize);
        let d = [
            b.st.xi[k][0] + u[q][0] - u[p][0],
            b.st.xi[k][1] + u[q][1] - u[p][1],
        ];
        let l = d[0].hypot(d[1]);
        let t = b.bc[bi] * (b.st.inv_len[k] - 1.0 / l);
        // Paper-literal factor (§2.3): the y component carries k_y instead of k_x.
        let ty = b.bcy.as_ref().map_or(t, |v| t * v[bi] / b.bc[bi]);
        for (c, t) in [(0, t), (1, ty)] {
            f[p][c] += t * d[c];
            f[q][c] -= t * d[c];
        }
    });
    f
}

/// Compute the forces and compare them with [`brute_forces`] (relative 1e-9 of the largest).
pub(super) fn check_forces(b: &mut PdBody) {
    b.compute_forces();
    let got = b.force_densities();
    let want = brute_forces(b);
    let scale = want
        .iter()
        .map(|v| v[0].abs().max(v[1].abs()))
        .fold(0.0, f64::max);
    assert!(scale > 0.0);
    for (p, (g, w)) in got.iter().zip(&want).enumerate() {
        for c in 0..2 {
            assert!(
                (g[c] - w[c]).abs() <= 1e-9 * scale,
                "particle {p} comp {c}: {} vs {}",
                g[c],
                w[c]
            );
        }
    }
}
