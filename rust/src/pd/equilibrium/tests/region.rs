//! Tests of a region at equilibrium: load columns, rank-1 updates, the watch, restart, secant
//! terms.

use crate::pd::body::PdBody;
use crate::pd::equilibrium::*;
use crate::pd::params::Role;
use crate::pd::test_util::{collared, corner_basis, embedded_nodal_forces, prescribe_basis};
use crate::pd::{BondLaw, Failure, PdParams};

/// A collared block with breakable bonds (s0 = 1e-4) and the bilinear basis of its bounding
/// box's four corners (8 columns).
fn region(nx: usize, ny: usize) -> (PdBody, Vec<(usize, usize, f64)>) {
    let params = PdParams {
        bond_law: BondLaw::Brittle(Failure::CriticalStretch(1e-4)),
        ..PdParams::paper()
    };
    let body = collared(nx, ny, 3, &params);
    let basis = corner_basis(&body);
    (body, basis)
}

/// A bending-like boundary motion growing with `t`: the right corners move apart.
fn boundary(t: f64, h: f64) -> Vec<f64> {
    vec![
        0.0,
        0.0,
        3e-4 * t * h,
        -1e-5 * t * h,
        -2e-4 * t * h,
        -1e-5 * t * h,
        0.0,
        0.0,
    ]
}

/// G and S of a region updated rank by rank equal a fresh condensation's (1e-9).
fn assert_same_condensation(reg: &CondensedRegion, fresh: &CondensedRegion) {
    let (dg, ds) = (rel_diff(&reg.g, &fresh.g), rel_diff(&reg.s, &fresh.s));
    assert!(dg < 1e-9, "G {dg}");
    assert!(ds < 1e-9, "S {ds}");
}

fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// Softening bonds: the region's secant iteration (a fresh condensation per round) reaches
/// the state that the PD body's own secant solve reaches with the same embedded
/// displacements (docs/physics.md §1.7): another method of the project.
#[test]
fn secant_equilibrium_matches_the_bodys_own_secant_solve() {
    let params = softening_params();
    let mk = || collared(14, 10, 3, &params);
    let (_, basis) = region(14, 10);
    let d = boundary(1.5, 0.02);
    let mut a = mk();
    let mut reg = CondensedRegion::new(
        &mut a,
        Columns {
            n_nodes: 4,
            basis: basis.clone(),
            ..Columns::default()
        },
        &RegionLog::default(),
    )
    .unwrap();
    reg.equilibrate(&mut a, &d, 0.05).unwrap();
    reg.write(&mut a, &d);
    let mut b = mk();
    prescribe_basis(&mut b, &basis, &d);
    let mut solver = EquilibriumSolver::new(&b).unwrap();
    let st = solver.solve_secant(&mut b, SECANT_TOL, 200).unwrap();
    assert!(st.converged && st.raised > 0, "{st:?}");
    let (ua, ub): (Vec<f64>, Vec<f64>) = (0..a.n_particles())
        .filter(|&p| a.roles()[p] == Role::Free)
        .flat_map(|p| {
            let (x, y) = (a.displacements()[p], b.displacements()[p]);
            [(x[0], y[0]), (x[1], y[1])]
        })
        .unzip();
    let diff = rel_diff(&ua, &ub);
    assert!(
        diff < 1e-5,
        "free displacements differ by {diff:e} of the largest"
    );
    assert!(
        reg.stats().factorisations > 1,
        "the accepted state is refactorised"
    );
}

/// Softening bonds: the secant rounds by low-rank terms on the last factor (the default) reach
/// the equilibrium of a fresh factorisation every round, level after level (the same state of
/// every bond, displacements within the tolerance of
/// `secant_equilibrium_matches_the_bodys_own_secant_solve`), with fewer factorisations.
/// Bilinear softening bonds that soften within a few levels of [`boundary`] on the 14 × 10
/// region.
fn softening_params() -> PdParams {
    PdParams {
        bond_law: BondLaw::Bilinear {
            tensile_strength: 2.2e6,
            fracture_energy: 2.0,
        },
        ..PdParams::paper()
    }
}

#[test]
fn secant_terms_reach_the_equilibrium_of_fresh_factorisations() {
    let params = softening_params();
    let (_, basis) = region(14, 10);
    let mut runs = Vec::new();
    for updates in [true, false] {
        let mut body = collared(14, 10, 3, &params);
        let mut reg = CondensedRegion::new(
            &mut body,
            Columns {
                n_nodes: 4,
                basis: basis.clone(),
                ..Columns::default()
            },
            &RegionLog::default(),
        )
        .unwrap();
        reg.set_secant_updates(updates);
        let mut u = Vec::new();
        for level in 1..=6 {
            let d = boundary(0.5 + 0.25 * level as f64, 0.02);
            reg.equilibrate(&mut body, &d, 0.05).unwrap();
            reg.write(&mut body, &d);
            u.push(body.displacements().to_vec());
        }
        let s: Vec<f64> = (0..64).map(|k| reg.s(k / 8, k % 8)).collect();
        runs.push((u, body.state_vectors(), s, reg.stats()));
    }
    let (a, b) = (&runs[0], &runs[1]);
    assert!(!b.1.softened.is_empty(), "the test must soften bonds");
    assert_eq!(a.1.softened, b.1.softened, "the same bonds soften");
    let sm = rel_diff(&a.1.max_stretch, &b.1.max_stretch);
    assert!(sm < 1e-5, "largest stretches differ by {sm:e}");
    for (level, (ua, ub)) in a.0.iter().zip(&b.0).enumerate() {
        let (fa, fb): (Vec<f64>, Vec<f64>) = ua
            .iter()
            .zip(ub)
            .flat_map(|(x, y)| [(x[0], y[0]), (x[1], y[1])])
            .unzip();
        let diff = rel_diff(&fa, &fb);
        assert!(
            diff < 1e-5,
            "level {level}: displacements differ by {diff:e}"
        );
    }
    assert!(rel_diff(&a.2, &b.2) < 1e-5, "S {}", rel_diff(&a.2, &b.2));
    assert!(a.3.updates > 0, "the secant terms were used: {:?}", a.3);
    assert!(
        a.3.factorisations < b.3.factorisations,
        "{} factorisations with secant terms, {} without",
        a.3.factorisations,
        b.3.factorisations
    );
}

/// A softening region keeps its secant terms from one solve to the next (no factorisation per
/// accepted state), and a restart replays them from the log (`RegionLog`): the restored
/// region's G, S and solution are the run's to the bit, and the next solves stay so.
#[test]
fn restore_replays_the_secant_terms_bit_for_bit() {
    let params = softening_params();
    let (_, basis) = region(14, 10);
    let columns = || Columns {
        n_nodes: 4,
        basis: basis.clone(),
        ..Columns::default()
    };
    let mut body = collared(14, 10, 3, &params);
    let mut reg = CondensedRegion::new(&mut body, columns(), &RegionLog::default()).unwrap();
    let mut level = 0;
    let mut log = RegionLog::default();
    while level < 12 {
        level += 1;
        let d = boundary(0.5 + 0.25 * level as f64, 0.02);
        reg.equilibrate(&mut body, &d, 0.05).unwrap();
        log = reg.update_log();
        if log.secant_batches.len() >= 2 {
            break;
        }
    }
    assert!(
        log.secant_batches.len() >= 2 && log.broken.is_empty(),
        "the test must keep secant terms over solves: {log:?}"
    );
    let fresh_factorisations = reg.stats().factorisations;
    assert!(
        fresh_factorisations < level + 1,
        "accepted states are not refactorised: {fresh_factorisations} factorisations in {level} solves"
    );
    let mut restored = collared(14, 10, 3, &params);
    restored.restore_state(&body.state_vectors()).unwrap();
    let mut back = CondensedRegion::new(&mut restored, columns(), &log).unwrap();
    assert!(back.g == reg.g && back.s == reg.s, "G and S bit for bit");
    assert_eq!(back.update_log(), log);
    for step in 1..=3 {
        let d = boundary(0.5 + 0.25 * (level + step) as f64, 0.02);
        reg.equilibrate(&mut body, &d, 0.05).unwrap();
        back.equilibrate(&mut restored, &d, 0.05).unwrap();
        reg.write(&mut body, &d);
        back.write(&mut restored, &d);
        assert!(back.s == reg.s, "S after {step} more solves");
        assert!(
            restored.displacements() == body.displacements(),
            "displacements after {step} more solves"
        );
    }
    // A log whose stiffnesses do not fit the factor is refused.
    let mut bad = log.clone();
    bad.secant_batches.push(1);
    assert!(CondensedRegion::new(&mut restored, columns(), &bad).is_err());
}

/// The free particles within `r` of the block's centre, and a load column pushing them
/// down: −1/n N each (1 N in all per unit magnitude).
fn centre_load(body: &PdBody, r: f64) -> (Vec<usize>, Vec<[f64; 2]>) {
    let x = body.positions();
    let n = x.len() as f64;
    let c = [
        x.iter().map(|p| p[0]).sum::<f64>() / n,
        x.iter().map(|p| p[1]).sum::<f64>() / n,
    ];
    let near: Vec<usize> = (0..body.n_particles())
        .filter(|&p| body.roles()[p] == Role::Free)
        .filter(|&p| (x[p][0] - c[0]).hypot(x[p][1] - c[1]) <= r)
        .collect();
    let mut f = vec![[0.0; 2]; body.n_particles()];
    for &p in &near {
        f[p][1] = -1.0 / near.len() as f64;
    }
    (near, f)
}

/// Load columns (module docs, docs/physics.md §5.11): G [D; λ] written into the body is the
/// body's direct solve with the same embedded displacements and the force λ F on its
/// particles; −S [D; λ] on the node columns is the bond force on the embedded particles
/// summed by Nᵀ (the region carries the load to its nodes); S is symmetric; and after a
/// dozen breaks the rank-1 updates of the load column equal a fresh condensation.
#[test]
fn a_region_with_a_load_column_is_the_direct_solve_and_its_nodal_forces() {
    let (mut body, basis) = region(14, 10);
    let h = 0.02;
    let (near, f) = centre_load(&body, 3.0 * body.params().spacing);
    assert!(near.len() > 10);
    let loaded = |body: &mut PdBody| {
        CondensedRegion::new(
            body,
            Columns {
                n_nodes: 4,
                basis: basis.clone(),
                loads: vec![f.clone()],
                ..Columns::default()
            },
            &RegionLog::default(),
        )
        .unwrap()
    };
    let mut reg = loaded(&mut body);
    assert_eq!(reg.n_cols(), 9);
    let mut d = boundary(0.5, h);
    d.push(-2e3);
    let check = |reg: &CondensedRegion, body: &PdBody| -> (f64, f64, f64) {
        let mut a = body.clone();
        prescribe_basis(&mut a, &basis, &d[..8]);
        reg.write(&mut a, &d);
        let mut b = body.clone();
        prescribe_basis(&mut b, &basis, &d[..8]);
        let lf: Vec<[f64; 2]> = f.iter().map(|v| [v[0] * d[8], v[1] * d[8]]).collect();
        b.set_external_forces(&lf).unwrap();
        let eq = EquilibriumSolver::new(&b).unwrap();
        eq.solve(&mut b).unwrap();
        let flat = |u: &[[f64; 2]]| -> Vec<f64> { u.iter().flat_map(|v| *v).collect() };
        let du = rel_diff(&flat(a.displacements()), &flat(b.displacements()));
        let want = embedded_nodal_forces(&eq, &b, &basis, 8);
        let mut got = [0.0; 8];
        reg.add_boundary_forces(&d, &mut got);
        let df = rel_diff(&got, &want);
        let smax = (0..81)
            .map(|k| reg.s(k / 9, k % 9).abs())
            .fold(0.0, f64::max);
        let asym = (0..81)
            .map(|k| (reg.s(k / 9, k % 9) - reg.s(k % 9, k / 9)).abs())
            .fold(0.0, f64::max)
            / smax;
        (du, df, asym)
    };
    let (du, df, asym) = check(&reg, &body);
    eprintln!("load column: u {du:.2e}, −S D {df:.2e}, asym {asym:.2e}");
    assert!(du < 1e-11, "u {du}");
    assert!(df < 1e-9, "nodal forces {df}");
    assert!(asym < 1e-9, "asym {asym}");
    // A dozen breaks by rank-1 updates, then a fresh region on the same bonds.
    let n = reg.watched.len();
    for b in (0..n).step_by(n / 12) {
        let s = reg.watched[b].spring;
        assert!(body.break_bond(s.i, s.j));
        reg.apply_break(&mut body, b).unwrap();
    }
    assert_eq!(reg.stats().factorisations, 1, "no refactor expected");
    let fresh = loaded(&mut body);
    assert_same_condensation(&reg, &fresh);
    let (du, df, _) = check(&reg, &body);
    assert!(
        du < 1e-9 && df < 1e-8,
        "after the breaks: u {du}, nodal forces {df}"
    );
}

#[test]
fn rank_one_updates_match_a_fresh_factorisation() {
    let (mut body, basis) = region(14, 10);
    let mut reg = CondensedRegion::new(
        &mut body,
        Columns {
            n_nodes: 4,
            basis: basis.clone(),
            ..Columns::default()
        },
        &RegionLog::default(),
    )
    .unwrap();
    // Break a dozen watched bonds spread over the list, a free–embedded one among them.
    let n = reg.watched.len();
    let mut picked = 0;
    for b in (0..n).step_by(n / 12) {
        let s = reg.watched[b].spring;
        assert!(body.break_bond(s.i, s.j));
        reg.apply_break(&mut body, b).unwrap();
        picked += 1;
    }
    assert_eq!(reg.stats().updates, picked);
    assert_eq!(reg.stats().factorisations, 1, "no refactor expected");
    let fresh = CondensedRegion::new(
        &mut body,
        Columns {
            n_nodes: 4,
            basis,
            ..Columns::default()
        },
        &RegionLog::default(),
    )
    .unwrap();
    assert_same_condensation(&reg, &fresh);
    // The stretches of the bonds still intact, and the watch's bounds on their rows.
    let d = boundary(1.0, 0.02);
    let (got, want) = (reg.stretches(&d), fresh.stretches(&d));
    let alive: Vec<f64> = got.iter().copied().filter(|v| v.is_finite()).collect();
    assert_eq!(alive.len(), want.len());
    assert!(rel_diff(&alive, &want) < 1e-9);
    let bounds: Vec<f64> = reg
        .watched
        .iter()
        .zip(&reg.a_norm)
        .filter(|(w, _)| w.alive)
        .map(|(_, &n)| n)
        .collect();
    for (b, n) in bounds.iter().zip(&fresh.a_norm) {
        assert!(*b >= n * (1.0 - 1e-12), "bound {b} below the norm {n}");
    }
    // At the updated solution the residual of the body's actual bonds vanishes.
    for p in 0..body.n_particles() {
        if body.roles()[p] == Role::Embedded {
            let mut u = [0.0; 2];
            for &(q, slot, w) in &reg.basis {
                if q == p {
                    u[0] += w * d[2 * slot];
                    u[1] += w * d[2 * slot + 1];
                }
            }
            body.set_prescribed(p, u);
        }
    }
    reg.write(&mut body, &d);
    let r = reg.residuals(&body).unwrap();
    assert!(r.linear < 1e-10, "residual {}", r.linear);
}

#[test]
fn watch_breaks_exactly_what_evaluating_every_bond_breaks() {
    let (body0, basis) = region(16, 12);
    let mut runs = Vec::new();
    for watch in [true, false] {
        let mut body = body0.clone();
        let mut reg = CondensedRegion::new(
            &mut body,
            Columns {
                n_nodes: 4,
                basis: basis.clone(),
                ..Columns::default()
            },
            &RegionLog::default(),
        )
        .unwrap();
        reg.set_watch(watch);
        let mut per_step = Vec::new();
        for n in 0..600 {
            let t = n as f64 / 600.0 * (1.0 + 0.05 * (n as f64 * 0.7).sin());
            per_step.push(
                reg.equilibrate(&mut body, &boundary(t, 0.05), 0.05)
                    .unwrap(),
            );
        }
        runs.push((
            per_step,
            body.state_vectors().broken,
            reg.g.clone(),
            reg.stats(),
        ));
    }
    let (a, b) = (&runs[0], &runs[1]);
    assert!(a.0.iter().sum::<usize>() > 10, "the test must break bonds");
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert!(
        a.2 == b.2,
        "G differs between the watch and the full evaluation"
    );
    assert!(
        a.3.skipped > 100,
        "the watch skipped only {} steps",
        a.3.skipped
    );
    assert_eq!(b.3.skipped, 0);
}

#[test]
fn restore_replays_the_log_bit_for_bit() {
    let (mut body, basis) = region(14, 10);
    let mut reg = CondensedRegion::new(
        &mut body,
        Columns {
            n_nodes: 4,
            basis: basis.clone(),
            ..Columns::default()
        },
        &RegionLog::default(),
    )
    .unwrap();
    let mut t = 0.0;
    while reg.stats().breaks < 5 {
        t += 0.01;
        reg.equilibrate(&mut body, &boundary(t, 0.05), 0.05)
            .unwrap();
    }
    assert_eq!(reg.stats().factorisations, 1);
    let log = reg.update_log();
    assert!(!log.is_empty());
    // A fresh body (as a restart builds it) with the run's state put back.
    let (mut fresh, _) = region(14, 10);
    fresh.restore_state(&body.state_vectors()).unwrap();
    let back = CondensedRegion::new(
        &mut fresh,
        Columns {
            n_nodes: 4,
            basis,
            ..Columns::default()
        },
        &log,
    )
    .unwrap();
    assert!(back.g == reg.g && back.s == reg.s && back.a_norm == reg.a_norm);
    assert_eq!(back.update_log(), log);
    // A log naming an intact bond is refused.
    let w = back.watched.iter().find(|w| w.alive).unwrap().spring;
    assert!(CondensedRegion::new(
        &mut fresh,
        Columns {
            n_nodes: 4,
            basis: reg.basis.clone(),
            ..Columns::default()
        },
        &RegionLog::of_breaks(&[[w.i, w.j]])
    )
    .is_err());
}
