//! Tests of the factorised body: direct solves, residuals, the superelement, the partition.

use std::time::Instant;

use faer::sparse::SparseColMat;
use faer::Side;

use crate::pd::body::PdBody;
use crate::pd::equilibrium::*;
use crate::pd::params::Role;
use crate::pd::particles::ParticleSet;
use crate::pd::test_util::collared;
use crate::pd::{BondLaw, Failure, PdParams, SurfaceCorrection};

/// Unbreakable bonds (the tests impose fields far above the paper's s0).
fn unbreakable() -> PdParams {
    PdParams {
        bond_law: BondLaw::Brittle(Failure::CriticalStretch(1.0)),
        ..PdParams::paper()
    }
}

/// Prescribe `field` on every non-free particle.
fn prescribe(b: &mut PdBody, field: &dyn Fn([f64; 2]) -> [f64; 2]) {
    for p in 0..b.n_particles() {
        if b.roles()[p] != Role::Free {
            let x = b.positions()[p];
            b.set_prescribed(p, field(x));
        }
    }
}

fn amax(u: &[[f64; 2]]) -> f64 {
    u.iter()
        .map(|v| v[0].abs().max(v[1].abs()))
        .fold(0.0, f64::max)
}

#[test]
fn uniform_strain_on_the_collar_gives_the_uniform_field() {
    // Every free particle has a complete family (collar of δ/dx = 3 layers), so the uniform
    // field is the exact discrete solution of the linearised equations, with the energy
    // surface correction on (complete families get the bulk factor 1) and without.
    let (exx, eyy, gxy) = (2e-5, -1e-5, 8e-6);
    let exact = |x: [f64; 2]| [exx * x[0] + 0.5 * gxy * x[1], 0.5 * gxy * x[0] + eyy * x[1]];
    for params in [
        unbreakable(),
        PdParams {
            surface_correction: SurfaceCorrection::None,
            ..unbreakable()
        },
    ] {
        let mut b = collared(20, 20, 3, &params);
        prescribe(&mut b, &exact);
        let eq = EquilibriumSolver::new(&b).unwrap();
        assert_eq!(eq.free_particles().len(), 400);
        assert_eq!(eq.stats().n_weak_dofs, 0);
        eq.solve(&mut b).unwrap();
        let u = b.displacements();
        let scale = amax(u);
        let worst = eq
            .free_particles()
            .iter()
            .map(|&p| {
                let w = exact(b.positions()[p]);
                (u[p][0] - w[0]).abs().max((u[p][1] - w[1]).abs())
            })
            .fold(0.0, f64::max)
            / scale;
        eprintln!("uniform strain: max |u − u_exact| / max |u| = {worst:.2e}");
        assert!(worst < 1e-10, "{worst}");
    }
}

#[test]
fn solve_agrees_with_adr_iterated_to_tolerance() {
    // A smooth non-uniform field on a collar with free top and bottom surfaces (surface
    // correction active there). ADR solves the nonlinear equations, this solver the
    // linearised ones: u_ADR(a) − u_eq(a) = a² w + (ADR's error) for a field of amplitude a,
    // since u_eq is linear in a. The relative difference is O(strain); the combination
    // d(a1) − (a1/a2) d(a2) of two amplitudes removes that term and leaves ADR's own error.
    let params = unbreakable();
    let field = |a: f64| {
        move |x: [f64; 2]| {
            [
                a * (1.0 * x[0] + 0.3 * (x[1] * 91.0).sin()),
                a * (-0.4 * x[1] + 0.2 * (x[0] * 57.0).cos()),
            ]
        }
    };
    let build = |a: f64| {
        let mut set = ParticleSet::grid_block(26, 20, params.spacing, [0.0; 2]);
        for p in 0..set.x.len() {
            if set.key[p][0] < 3 || set.key[p][0] >= 23 {
                set.role[p] = Role::Embedded;
            }
        }
        let mut b = PdBody::new(set, &params, &[]).unwrap();
        prescribe(&mut b, &field(a));
        b
    };
    let tol = 1e-10;
    let mut rel_diff = Vec::new();
    for a in [1e-7, 1e-5] {
        let mut adr = build(a);
        let stats = adr.iterate_to_tolerance(tol, 400_000);
        assert!(stats.iterations < 400_000, "ADR did not converge");
        let mut lin = build(a);
        let eq = EquilibriumSolver::new(&lin).unwrap();
        eq.solve(&mut lin).unwrap();
        let (ua, ul) = (adr.displacements(), lin.displacements());
        let scale = amax(ul);
        let d: Vec<f64> = eq
            .free_particles()
            .iter()
            .flat_map(|&p| (0..2).map(move |c| (ua[p][c] - ul[p][c]) / scale))
            .collect();
        let diff = d.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let r_adr = eq.residuals(&adr).unwrap();
        let r_lin = eq.residuals(&lin).unwrap();
        eprintln!(
            "amplitude {a:.0e}: ADR {} iterations to {tol:.0e}; max |u_ADR − u_eq| / max |u| = \
             {diff:.2e}; residuals at u_eq: linear {:.2e}, nonlinear {:.2e}; at u_ADR: \
             linear {:.2e}, nonlinear {:.2e}",
            stats.iterations, r_lin.linear, r_lin.nonlinear, r_adr.linear, r_adr.nonlinear
        );
        assert!(r_lin.linear <= 1e-8);
        // The difference is the linearisation's: the nonlinear residual at u_eq is of its size.
        assert!(r_lin.nonlinear > 10.0 * r_lin.linear);
        assert!(diff < 100.0 * a, "{diff}");
        rel_diff.push((a, d));
    }
    let ((a1, d1), (a2, d2)) = (&rel_diff[0], &rel_diff[1]);
    let rest = d1
        .iter()
        .zip(d2)
        .map(|(x, y)| (x - a1 / a2 * y).abs())
        .fold(0.0, f64::max);
    eprintln!("ADR − equilibrium without the linearisation term: {rest:.2e} (of max |u|)");
    assert!(rest < 1e-8, "{rest}");
}

#[test]
fn secant_equilibrium_agrees_with_adr_on_a_softening_notched_strip() {
    // A strip with a notch from the bottom to mid-height, the left collar fixed and the right
    // one pulled in x in four increments, bilinear bonds: the bonds ahead of the notch tip
    // soften. ADR relaxes the nonlinear bond pass at each increment, the secant iteration the
    // linearised one: displacements and largest stretches agree to the linearisation's size.
    use crate::pd::BondLaw;
    use crate::pd::Precrack;
    let params = PdParams {
        youngs_modulus: 30e9,
        bond_law: BondLaw::Bilinear {
            tensile_strength: 3e6,
            fracture_energy: 100.0,
        },
        ..PdParams::paper()
    };
    let (nx, ny) = (30, 16);
    let dx = params.spacing;
    let notch = Precrack {
        from: [15.0 * dx, 0.0],
        to: [15.0 * dx, 8.0 * dx],
        width: 0.0,
    };
    let build = || {
        let mut set = ParticleSet::grid_block(nx, ny, dx, [0.0; 2]);
        for p in 0..set.x.len() {
            if set.key[p][0] < 3 {
                set.role[p] = Role::Fixed;
            } else if set.key[p][0] >= nx as i64 - 3 {
                set.role[p] = Role::Embedded;
            }
        }
        PdBody::new(set, &params, &[notch]).unwrap()
    };
    const NINC: usize = 10;
    let (mut adr, mut lin) = (build(), build());
    let mut eq = EquilibriumSolver::new(&lin).unwrap();
    let u_end = 0.5 * params.critical_stretch() * (nx as f64 * dx);
    let pull = |b: &mut PdBody, u: f64| {
        for p in 0..b.n_particles() {
            if b.roles()[p] == Role::Embedded {
                b.set_prescribed(p, [u, 0.0]);
            }
        }
    };
    for inc in 1..=NINC {
        let u = u_end * inc as f64 / NINC as f64;
        pull(&mut adr, u);
        // The free particles start from the previous state plus the increment's uniform
        // strain (a jump of the collar alone would overstretch, and so soften, its bonds).
        let (prev, pos) = (adr.displacements().to_vec(), adr.positions().to_vec());
        let (x0, x1) = (2.5 * dx, (nx as f64 - 3.5) * dx);
        adr.initialize_free(&|x| {
            let p = pos.iter().position(|q| *q == x).unwrap();
            [
                prev[p][0] + u_end / NINC as f64 * (x[0] - x0) / (x1 - x0),
                prev[p][1],
            ]
        });
        let st = adr.iterate_to_tolerance(1e-11, 200_000);
        assert!(st.iterations < 200_000, "ADR did not converge");
        pull(&mut lin, u);
        let sec = eq.solve_secant(&mut lin, 1e-6, 100).unwrap();
        assert!(sec.converged);
        let d = adr
            .displacements()
            .iter()
            .zip(lin.displacements())
            .map(|(a, l)| (a[0] - l[0]).abs().max((a[1] - l[1]).abs()))
            .fold(0.0, f64::max)
            / amax(lin.displacements());
        eprintln!(
            "increment {inc}: ADR {} iterations, {} softened; secant {} solves, {} raises, {} \
             softened; diff {d:.2e}",
            st.iterations,
            adr.softened_bonds().len(),
            sec.iterations,
            sec.raised,
            lin.softened_bonds().len()
        );
    }
    let (sa, sl) = (adr.softened_bonds(), lin.softened_bonds());
    assert!(sl.len() > 10, "the test must soften bonds: {}", sl.len());
    assert_eq!(adr.broken_bonds() + lin.broken_bonds(), 0);
    let (ua, ul) = (adr.displacements(), lin.displacements());
    let diff = ua
        .iter()
        .zip(ul)
        .map(|(a, l)| (a[0] - l[0]).abs().max((a[1] - l[1]).abs()))
        .fold(0.0, f64::max)
        / amax(ul);
    let sm_l: std::collections::HashMap<[usize; 2], f64> = sl.iter().copied().collect();
    let s0 = params.critical_stretch();
    // Bonds just past s0 in one solution may be just below it in the other.
    let mut worst: f64 = 0.0;
    for (pq, sm) in &sa {
        let other = sm_l.get(pq).copied().unwrap_or(s0);
        worst = worst.max((sm - other).abs() / s0);
    }
    eprintln!(
        "softened bonds: ADR {}, secant {}; max |u_ADR − u_eq| / max |u| = {diff:.2e}; \
         max |Δ s_max| / s0 = {worst:.2e}",
        sa.len(),
        sl.len()
    );
    assert!(diff < 5e-4, "{diff}");
    assert!(worst < 5e-4, "{worst}");
}

#[test]
fn residual_is_tiny_at_the_solution_and_large_off_it() {
    let params = unbreakable();
    let mut b = collared(20, 20, 3, &params);
    prescribe(&mut b, &|x| {
        [1e-5 * (x[0] * 40.0).sin(), 2e-5 * x[0] * x[1] * 30.0]
    });
    let eq = EquilibriumSolver::new(&b).unwrap();
    eq.solve(&mut b).unwrap();
    let r = eq.residuals(&b).unwrap();
    eprintln!(
        "residual at the solution: linear {:.2e}, nonlinear {:.2e}, scale {:.3e} N/m³",
        r.linear, r.nonlinear, r.scale
    );
    assert!(r.linear <= 1e-8, "{r:?}");
    assert!(r.scale > 0.0);
    // Perturb one free particle by 1 % of the largest displacement.
    let p = eq.free_particles()[210];
    let mut u = b.displacements()[p];
    u[0] += 0.01 * amax(b.displacements());
    let ij = b.pidx(p);
    b.u_view.take();
    PdBody::put(&mut b.u, ij, u);
    let r2 = eq.residuals(&b).unwrap();
    eprintln!("perturbed: linear {:.2e}", r2.linear);
    assert!(r2.linear > 1e-3, "{r2:?}");
}

#[test]
fn superelement_is_symmetric_and_reproduces_the_direct_solve() {
    // Embedding: the bilinear shape functions of one quad around the whole body (4 nodes,
    // 8 columns), as coupling/embedding.rs would give for one host element.
    let params = unbreakable();
    let mut b = collared(20, 20, 3, &params);
    for p in 0..b.n_particles() {
        if b.roles()[p] == Role::Fixed {
            // Fixed at rest (the superelement's assumption).
            b.set_prescribed(p, [0.0; 2]);
        }
    }
    let eq = EquilibriumSolver::new(&b).unwrap();
    let side = 26.0 * params.spacing;
    let mut basis = Vec::new();
    for (r, &p) in eq.embedded_particles().iter().enumerate() {
        let x = b.positions()[p];
        let (s, t) = (x[0] / side, x[1] / side);
        let w = [(1.0 - s) * (1.0 - t), s * (1.0 - t), s * t, (1.0 - s) * t];
        for (node, wn) in w.iter().enumerate() {
            for c in 0..2 {
                basis.push((2 * r + c, 2 * node + c, *wn));
            }
        }
    }
    let se = eq.condense(8, &basis, &[]).unwrap();
    let smax = (0..8)
        .flat_map(|a| (0..8).map(move |c| (a, c)))
        .map(|(a, c)| se.s(a, c).abs())
        .fold(0.0, f64::max);
    let asym = (0..8)
        .flat_map(|a| (0..8).map(move |c| (a, c)))
        .map(|(a, c)| (se.s(a, c) - se.s(c, a)).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "S: max |S| {smax:.3e} N/m, max |S − Sᵀ| / max |S| = {:.2e}",
        asym / smax
    );
    assert!(asym <= 1e-10 * smax);
    for a in 0..8 {
        assert!(se.s(a, a) > 0.0);
    }
    // A master displacement d: G d against the direct solve with u_e = N d.
    let d = [1e-5, -2e-5, 3e-5, 0.5e-5, -1e-5, 2e-5, 0.7e-5, -0.3e-5];
    let mut ue = vec![[0.0; 2]; eq.embedded_particles().len()];
    for &(r, c, w) in &basis {
        ue[r / 2][r % 2] += w * d[c];
    }
    let direct = eq.solve_embedded(&ue).unwrap();
    let via_g = se.free_displacements(&d);
    let err = direct
        .iter()
        .zip(&via_g)
        .map(|(a, g)| (a[0] - g[0]).abs().max((a[1] - g[1]).abs()))
        .fold(0.0, f64::max)
        / amax(&direct);
    eprintln!("G d vs direct solve: {err:.2e}");
    assert!(err < 1e-12, "{err}");
    // S d against the bond forces on the embedded particles of that solution: Nᵀ f_e = −S d.
    for (r, &p) in eq.embedded_particles().iter().enumerate() {
        b.set_prescribed(p, ue[r]);
    }
    eq.solve(&mut b).unwrap();
    let fe = eq.reaction(&b).unwrap();
    let mut ntf = [0.0; 8];
    for &(r, c, w) in &basis {
        ntf[c] += w * fe[r / 2][r % 2];
    }
    let sd = se.stiffness_force(&d);
    let fmax = sd.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for c in 0..8 {
        assert!(
            (ntf[c] + sd[c]).abs() <= 1e-9 * fmax,
            "{c}: {} vs {}",
            ntf[c],
            -sd[c]
        );
    }
}

#[test]
fn detached_particle_and_broken_bonds_keep_the_factor_regular() {
    let params = unbreakable();
    let mut b = collared(12, 12, 3, &params);
    prescribe(&mut b, &|x| [1e-5 * x[0], -0.5e-5 * x[1]]);
    let eq0 = EquilibriumSolver::new(&b).unwrap();
    let p = eq0.free_particles()[60];
    // Cut every bond of particle p, and one bond of a neighbour.
    let pairs: Vec<[usize; 2]> = b
        .bond_pairs()
        .into_iter()
        .filter(|&[i, j]| i == p || j == p)
        .collect();
    assert!(pairs.len() > 20);
    for [i, j] in &pairs {
        assert!(b.break_bond(*i, *j));
    }
    let mut eq = eq0.clone();
    eq.refactor(&b).unwrap();
    assert_eq!(eq.classes()[p], DofClass::Detached);
    assert_eq!(eq.stats().symbolic_analyses, 2);
    // The neighbours keep enough bonds: no weak spring anywhere.
    assert_eq!(eq.stats().n_weak_dofs, 0);
    let before = b.displacements()[p];
    eq.solve(&mut b).unwrap();
    assert_eq!(b.displacements()[p], before);
    let r = eq.residuals(&b).unwrap();
    assert!(r.linear <= 1e-12, "{r:?}");
    // A further break with the same unknowns reuses the symbolic analysis.
    let q = eq.free_particles()[10];
    let [i, j] = b
        .bond_pairs()
        .into_iter()
        .find(|&[i, j]| (i == q || j == q) && b.bond_alive(i, j))
        .unwrap();
    let (k, a) = eq.bond_vector(i, j).unwrap();
    assert!(k > 0.0 && !a.is_empty());
    b.break_bond(i, j);
    eq.refactor(&b).unwrap();
    assert_eq!(eq.stats().symbolic_analyses, 2);
    assert_eq!(eq.stats().factorisations, 3);
    assert!(eq.bond_vector(i, j).is_none());
}

#[test]
fn hanging_particle_gets_a_directional_spring_and_a_fragment_detaches() {
    let params = unbreakable();
    let mut b = collared(12, 12, 3, &params);
    prescribe(&mut b, &|x| [1e-5 * x[0], -0.5e-5 * x[1]]);
    let eq0 = EquilibriumSolver::new(&b).unwrap();
    let keys = b.keys().to_vec();
    let at = |i: i64, j: i64| (0..keys.len()).find(|&p| keys[p] == [i, j]).unwrap();
    // Particle (8, 8) keeps only its bond to (9, 8): it hangs along x.
    let p = at(8, 8);
    let q = at(9, 8);
    for [i, j] in b.bond_pairs() {
        if (i == p || j == p) && i != q && j != q {
            b.break_bond(i, j);
        }
    }
    let mut eq = eq0.clone();
    eq.refactor(&b).unwrap();
    assert!(matches!(eq.classes()[p], DofClass::Free(_)));
    let (_, weak) = eq.weak_spring();
    assert_eq!(weak.len(), 1, "{weak:?}");
    let v = weak[0].1.expect("a directional spring");
    assert!(
        v[0].abs() < 1e-9 && (v[1].abs() - 1.0).abs() < 1e-9,
        "{v:?}"
    );
    eq.solve(&mut b).unwrap();
    assert!(eq.residuals(&b).unwrap().linear <= 1e-12);
    // Cut the 2 × 2 block at (4..6, 4..6) loose: it detaches as a whole.
    let block: Vec<usize> = (4..6)
        .flat_map(|i| (4..6).map(move |j| (i, j)))
        .map(|(i, j)| at(i, j))
        .collect();
    for [i, j] in b.bond_pairs() {
        if block.contains(&i) != block.contains(&j) {
            b.break_bond(i, j);
        }
    }
    eq.refactor(&b).unwrap();
    for &m in &block {
        assert_eq!(eq.classes()[m], DofClass::Detached);
    }
}

#[test]
#[ignore = "a measurement, not a check (the full tier skips measure_*): cargo test --release -p pdnsm measure_case1_sized -- --ignored --nocapture"]
fn measure_case1_sized_factor_cost() {
    let params = PdParams::paper();
    let mut b = collared(50, 100, 3, &params);
    prescribe(&mut b, &|x| [1e-5 * x[1], -2e-5 * x[0]]);
    let t = Instant::now();
    let eq = EquilibriumSolver::new(&b).unwrap();
    let build = t.elapsed().as_secs_f64();
    let t = Instant::now();
    eq.solve(&mut b).unwrap();
    let solve = t.elapsed().as_secs_f64();
    let st = eq.stats();
    let pattern = SparseColMat::<usize, f64>::try_new_from_triplets(
        st.n_free_dofs,
        st.n_free_dofs,
        &crate::pd::equilibrium::partition::lower_pattern(eq.free.len(), &eq.pattern),
    )
    .unwrap();
    let l = faer::sparse::linalg::cholesky::factorize_symbolic_cholesky(
        pattern.symbolic(),
        Side::Lower,
        Default::default(),
        Default::default(),
    )
    .unwrap();
    let r = eq.residuals(&b).unwrap();
    eprintln!(
        "50 x 100: {} DOFs, nnz(K_ff lower) {}, nnz(L) {}, symbolic {:.3} s, numeric {:.3} s, \
         new {build:.3} s, solve {solve:.4} s, residual {:.2e}, nonlinear {:.2e}",
        st.n_free_dofs,
        st.nnz_lower,
        l.len_val(),
        st.symbolic_seconds,
        st.numeric_seconds,
        r.linear,
        r.nonlinear
    );
}
