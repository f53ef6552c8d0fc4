//! Integration tests of the FE master model (docs/physics.md §4–5.2, §7, §8.1) against independent
//! numbers: a dense nalgebra static solve and eigen-solve, the patch test's exact linear field, the
//! conserved energy of central difference, and the reference values of docs/physics.md.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use pdnsm::fe::master::{Control, LeadControl, LeadLoad, LoadKind, Master, NodalLoad};
use pdnsm::fe::mesh::Mesh;
use pdnsm::fe::q4::{self, Elastic2d};
use pdnsm::fe::Observation;
use pdnsm::Error;

const E: f64 = 22e9;
const NU: f64 = 1.0 / 3.0;
const T: f64 = 0.2;
const RHO: f64 = 2400.0;

fn concrete() -> Elastic2d {
    Elastic2d {
        youngs_modulus: E,
        poissons_ratio: NU,
        thickness: T,
        plane: pdnsm::fe::q4::Plane::Stress,
    }
}

fn lines(a: f64, b: f64, n: usize) -> Vec<f64> {
    (0..=n).map(|i| a + (b - a) * i as f64 / n as f64).collect()
}

/// The paper's 76-element mesh (docs/physics.md §8.1): a 0.1 m first column, then 18 of 0.05 m.
fn paper_mesh() -> Mesh {
    let mut x = vec![0.0];
    x.extend((0..=18).map(|k| 0.1 + 0.05 * k as f64));
    Mesh::grid(&x, &lines(0.0, 0.2, 4)).unwrap()
}

/// Master with every node at x = 0 fixed in x and y (docs/physics.md §8.1).
fn clamped(mesh: Mesh) -> Master {
    let mut m = Master::new(mesh, concrete(), RHO).unwrap();
    for n in m.mesh().nodes_in_box([0.0, 0.0, 0.0, 0.2], 1e-9) {
        m.fix(n, 0);
        m.fix(n, 1);
    }
    m
}

/// Dense global K (all DOFs) assembled independently from the element matrices.
fn dense_k(m: &Master) -> DMatrix<f64> {
    let n = m.n_dofs();
    let mut k = DMatrix::zeros(n, n);
    for e in 0..m.mesh().n_elements() {
        if !m.is_active(e) {
            continue;
        }
        let ke = m.element_stiffness(e);
        let dofs = m.dofs_of(e);
        for r in 0..8 {
            for c in 0..8 {
                k[(dofs[r], dofs[c])] += ke[r][c];
            }
        }
    }
    k
}

fn free(m: &Master) -> Vec<usize> {
    (0..m.n_dofs()).filter(|&i| !m.is_fixed(i)).collect()
}

/// Dense static solve K_ff u_f = F_f.
fn static_solve(m: &Master, f: &[f64]) -> Vec<f64> {
    let k = dense_k(m);
    let fr = free(m);
    let kff = DMatrix::from_fn(fr.len(), fr.len(), |r, c| k[(fr[r], fr[c])]);
    let ff = DVector::from_fn(fr.len(), |r, _| f[fr[r]]);
    let u = kff.cholesky().expect("K_ff positive definite").solve(&ff);
    let mut out = vec![0.0; m.n_dofs()];
    for (r, &i) in fr.iter().enumerate() {
        out[i] = u[r];
    }
    out
}

/// Eigenvalues of M⁻¹K on the free DOFs, dense (ascending).
fn dense_eigenvalues(m: &Master) -> Vec<f64> {
    let k = dense_k(m);
    let fr = free(m);
    let s = |i: usize| 1.0 / m.mass()[i].sqrt();
    let a = DMatrix::from_fn(fr.len(), fr.len(), |r, c| {
        s(fr[r]) * k[(fr[r], fr[c])] * s(fr[c])
    });
    let mut ev: Vec<f64> = SymmetricEigen::new(a).eigenvalues.iter().copied().collect();
    ev.sort_by(|a, b| a.partial_cmp(b).unwrap());
    ev
}

fn tip_load(m: &mut Master, kind: LoadKind) {
    let nodes = m.mesh().nodes_in_box([1.0, 0.0, 1.0, 0.2], 1e-9);
    assert_eq!(nodes.len(), 5);
    m.add_load(NodalLoad {
        nodes,
        direction: [0.0, -1.0],
        kind,
        control: Control::Force,
        plate: false,
    })
    .unwrap();
}

#[test]
fn patch_test_distorted_2x2_constant_strain_is_exact() {
    // 2×2 patch on [0,2]², interior node moved off-centre: the 4 elements are all distorted.
    let mut nodes = Vec::new();
    for j in 0..3 {
        for i in 0..3 {
            nodes.push([i as f64, j as f64]);
        }
    }
    nodes[4] = [1.23, 0.81];
    nodes[1] = [1.1, 0.0];
    nodes[5] = [2.0, 0.9];
    let elements = vec![[0, 1, 4, 3], [1, 2, 5, 4], [3, 4, 7, 6], [4, 5, 8, 7]];
    let mesh = Mesh::new(nodes.clone(), elements).unwrap();
    let mut m = Master::new(mesh, concrete(), RHO).unwrap();
    // linear field u = a + B x
    let lin = |p: [f64; 2]| {
        [
            1e-4 + 2e-4 * p[0] - 1e-4 * p[1],
            -3e-5 + 5e-5 * p[0] + 3e-4 * p[1],
        ]
    };
    let exact_strain = [2e-4, 3e-4, -1e-4 + 5e-5];
    // boundary nodes prescribed (fixed DOFs carry their value through set_state? no: fixed DOFs are
    // zero). Solve K_ii u_i = −K_ib u_b for the interior node with nalgebra instead.
    let k = dense_k(&m);
    let mut ub = vec![0.0; 18];
    for (n, p) in nodes.iter().enumerate() {
        let u = lin(*p);
        ub[2 * n] = u[0];
        ub[2 * n + 1] = u[1];
    }
    let interior = [8usize, 9];
    let kii = DMatrix::from_fn(2, 2, |r, c| k[(interior[r], interior[c])]);
    let mut rhs = DVector::zeros(2);
    for r in 0..2 {
        for c in 0..18 {
            if !interior.contains(&c) {
                rhs[r] -= k[(interior[r], c)] * ub[c];
            }
        }
    }
    let ui = kii.lu().solve(&rhs).unwrap();
    let u4 = lin(nodes[4]);
    assert!((ui[0] - u4[0]).abs() < 1e-10 * u4[0].abs());
    assert!((ui[1] - u4[1]).abs() < 1e-10 * u4[1].abs());
    // internal force of the linear field vanishes at the interior node (element-by-element K·D)
    let mut f = vec![0.0; 18];
    m.internal_force(&ub, &mut f);
    let fscale = f.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    assert!(f[8].abs() < 1e-12 * fscale && f[9].abs() < 1e-12 * fscale);
    // and every Gauss point of every element sees the exact constant strain
    m.set_state(&ub, &[0.0; 18], 0).unwrap();
    for e in 0..4 {
        for g in m.gauss_strains(e) {
            for c in 0..3 {
                assert!((g[c] - exact_strain[c]).abs() < 1e-10 * 3e-4, "{g:?}");
            }
        }
    }
    // strain energy = ½ εᵀDε · area · t
    let s = q4::stress(&concrete(), exact_strain);
    let w =
        0.5 * (s[0] * exact_strain[0] + s[1] * exact_strain[1] + s[2] * exact_strain[2]) * 4.0 * T;
    assert!((m.strain_energy() - w).abs() < 1e-10 * w);
    // the patch's max principal strain is ε1 of the constant field in every element
    let e1 = q4::max_principal_strain(exact_strain);
    for v in m.element_max_principal_strain() {
        assert!((v - e1).abs() < 1e-10 * e1);
    }
    m.fix(4, 0);
    assert!(m.is_fixed(8));
}

#[test]
fn cantilever_damped_run_settles_to_static_deflection() {
    let mut m = clamped(Mesh::grid(&lines(0.0, 1.0, 20), &lines(0.0, 0.2, 4)).unwrap());
    assert_eq!(m.mesh().n_elements(), 80);
    tip_load(&mut m, LoadKind::Constant(1000.0));
    let n = m.n_dofs();
    let mut f = vec![0.0; n];
    m.external_force(0, &mut f);
    assert!((f.iter().sum::<f64>() + 1000.0).abs() < 1e-9);
    // independent dense static solve
    let u = static_solve(&m, &f);
    let tip: Vec<usize> = m.mesh().nodes_in_box([1.0, 0.0, 1.0, 0.2], 1e-9);
    let u_static = tip.iter().map(|&k| -u[2 * k + 1]).sum::<f64>() / 5.0;
    println!("static mean tip deflection {u_static:.6e} m");
    assert!(
        (u_static - 1.1281e-4).abs() < 1e-3 * 1.1281e-4,
        "{u_static}"
    );
    // damped explicit run: α = 2ω1, Δt = 0.9 Δt_cr; mass-proportional damping decays every mode at
    // α/2 ≈ 600 1/s, so 5000 steps (≈ 0.07 s) leave ~e^-40 of the transient.
    let dt = 0.9 * m.critical_time_step();
    let alpha = m.default_damping();
    for _ in 0..5000 {
        let step = m.step_count();
        m.external_force(step, &mut f);
        m.step(dt, alpha, &f);
    }
    let u_dyn = m.loaded_displacement();
    println!("explicit mean tip deflection {u_dyn:.6e} m (dt {dt:.4e}, alpha {alpha:.2})");
    assert!((u_dyn - 1.1281e-4).abs() < 1e-3 * 1.1281e-4);
    assert!((u_dyn - u_static).abs() < 1e-6 * u_static);
    assert_eq!(m.step_count(), 5000);
    // fixed DOFs stayed exactly zero
    for i in 0..n {
        if m.is_fixed(i) {
            assert_eq!(m.d()[i], 0.0);
        }
    }
    // Euler–Bernoulli tip deflection PL³/(3EI) = 0.11364 mm: the Q4 mesh is slightly stiffer
    assert!(u_dyn < 1.1364e-4 * 1.0 && u_dyn > 0.97 * 1.1364e-4);
}

#[test]
fn undamped_free_vibration_conserves_central_difference_energy() {
    // Leapfrog conserves H^n = ½ (Ḋ^{n−1/2})ᵀ M Ḋ^{n+1/2} + ½ (D^n)ᵀ K D^n exactly for linear K
    // (multiply Eq. 25 with α = 0 by (Ḋ^{n−1/2} + Ḋ^{n+1/2})/2 ... the telescoping identity), so it is
    // conserved to round-off at any stable Δt. The "whole-step" energy with v̄ = average of the two
    // half-step velocities, E = ½ v̄ᵀMv̄ + ½DᵀKD = H + ⅛Δt²(KD)ᵀM⁻¹(KD), oscillates by
    // O((ω_max Δt)²) instead, so it is only checked against its bound E ≤ H/(1 − (ω_max Δt/2)²).
    let mut m = clamped(Mesh::grid(&lines(0.0, 1.0, 20), &lines(0.0, 0.2, 4)).unwrap());
    let n = m.n_dofs();
    let lmax = m.max_eigenvalue(None);
    let dt = 0.9 * 2.0 / lmax.sqrt();
    // a rough initial displacement that excites every mode
    let mut s = 12345u64;
    let d0: Vec<f64> = (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            1e-5 * (((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5)
        })
        .collect();
    m.set_state(&d0, &vec![0.0; n], 0).unwrap();
    let zero = vec![0.0; n];
    let h0 = m.strain_energy();
    assert!(h0 > 0.0);
    let r = (dt * lmax.sqrt() / 2.0).powi(2);
    let (mut max_dev, mut max_whole) = (0.0f64, 0.0f64);
    for _ in 0..10_000 {
        let v_old = m.v().to_vec();
        let u = m.strain_energy();
        m.step(dt, 0.0, &zero);
        let v_new = m.v();
        let mut kin = 0.0;
        let mut whole = 0.0;
        for i in 0..n {
            kin += 0.5 * m.mass()[i] * v_old[i] * v_new[i];
            let vb = 0.5 * (v_old[i] + v_new[i]);
            whole += 0.5 * m.mass()[i] * vb * vb;
        }
        let h = kin + u;
        max_dev = max_dev.max((h - h0).abs() / h0);
        max_whole = max_whole.max((whole + u) / h0);
        assert!(whole + u <= h0 / (1.0 - r) * (1.0 + 1e-9));
    }
    println!("max relative drift of H: {max_dev:.3e}; max whole-step E/H0: {max_whole:.4}");
    assert!(max_dev < 1e-6, "energy drift {max_dev}");
}

#[test]
fn paper_mesh_critical_step_and_first_frequency() {
    let m = clamped(paper_mesh());
    assert_eq!(m.mesh().n_elements(), 76);
    assert_eq!(m.mesh().n_nodes(), 100);
    let dt = m.critical_time_step();
    let w1 = m.first_frequency();
    println!("76-element mesh: dt_cr = {dt:.5e} s, omega1 = {w1:.3} rad/s");
    assert!((dt - 1.549e-5).abs() < 5e-3 * 1.549e-5, "{dt}");
    assert!((w1 - 614.7).abs() < 5e-3 * 614.7, "{w1}");
    // independent dense eigen-solve
    let ev = dense_eigenvalues(&m);
    let (lmin, lmax) = (ev[0], *ev.last().unwrap());
    assert!((m.max_eigenvalue(None) - lmax).abs() < 1e-8 * lmax);
    assert!((w1 - lmin.sqrt()).abs() < 1e-8 * lmin.sqrt());
    assert!((m.default_damping() - 2.0 * w1).abs() < 1e-12 * w1);
    // element bound of §4.5: the mesh step lies above the smallest element bound (1.348e-5 s)
    assert!(dt > 1.348e-5);
}

#[test]
fn max_eigenvalue_with_extra_operator_and_removed_elements() {
    let mut m = clamped(Mesh::grid(&lines(0.0, 0.4, 8), &lines(0.0, 0.1, 2)).unwrap());
    let l = m.max_eigenvalue(None);
    let ev = dense_eigenvalues(&m);
    assert!((l - ev.last().unwrap()).abs() < 1e-8 * l);
    // X = K: M⁻¹(2K) doubles every eigenvalue
    let kop = |x: &[f64], y: &mut [f64]| {
        let mut t = vec![0.0; x.len()];
        m.internal_force(x, &mut t);
        for (yi, ti) in y.iter_mut().zip(&t) {
            *yi += ti;
        }
    };
    let l2 = m.max_eigenvalue(Some(&kop));
    assert!((l2 - 2.0 * l).abs() < 1e-8 * l);
    // X = −K_s for the elements of column 0: the same as removing them from K only
    let col0: Vec<usize> = m.mesh().elements_in_box([0.0, 0.0, 0.05, 0.1], 1e-9);
    assert_eq!(col0, vec![0, 8]);
    let ks = |x: &[f64], y: &mut [f64]| {
        let mut t = vec![0.0; x.len()];
        m.add_element_forces(&col0, x, &mut t);
        for (yi, ti) in y.iter_mut().zip(&t) {
            *yi -= ti;
        }
    };
    let l3 = m.max_eigenvalue(Some(&ks));
    assert!(l3.is_finite() && l3 > 0.0 && l3 <= l * (1.0 + 1e-8));
    // removing elements from K and M: nodes only in them become fixed, no NaN anywhere
    let mass_before: f64 = m.mass().iter().sum();
    m.remove_elements(&[0, 8, 999]);
    assert!(!m.is_active(0) && !m.is_active(8) && m.is_active(1));
    let mass_after: f64 = m.mass().iter().sum();
    let removed = 2.0 * RHO * T * 2.0 * 0.05 * 0.05;
    assert!((mass_before - mass_after - removed).abs() < 1e-9 * mass_before);
    // nodes at x = 0 were clamped anyway; nodes at x = 0.05 keep mass from column 1
    let n005 = m.mesh().nodes_in_box([0.05, 0.0, 0.05, 0.1], 1e-9);
    for &k in &n005 {
        assert!(!m.is_fixed(2 * k) && m.mass()[2 * k] > 0.0);
    }
    let l4 = m.max_eigenvalue(None);
    let ev4 = dense_eigenvalues(&m);
    assert!((l4 - ev4.last().unwrap()).abs() < 1e-8 * l4);
    // the model now floats (column 0 removed, its clamp gone): ω1 = 0, no NaN
    let w = m.first_frequency();
    assert!(w.is_finite() && w < 1.0, "{w}");
    assert!(m.critical_time_step().is_finite());
}

#[test]
fn loads_state_and_input_errors() {
    let mut m = clamped(paper_mesh());
    let n = m.n_dofs();
    assert_eq!(m.load_magnitude(10), 0.0);
    assert_eq!(m.loaded_displacement(), 0.0);
    let tip = m.mesh().nodes_in_box([1.0, 0.1, 1.0, 0.1], 1e-9);
    assert_eq!(tip.len(), 1);
    m.add_load(NodalLoad {
        nodes: tip.clone(),
        direction: [0.0, -2.0],
        kind: LoadKind::Ramp { increment: 0.03 },
        control: Control::Force,
        plate: false,
    })
    .unwrap();
    assert!((m.load_magnitude(51_500) - 1545.0).abs() < 1e-9);
    let mut f = vec![1.0; n];
    m.external_force(100, &mut f);
    assert!((f[2 * tip[0] + 1] + 3.0).abs() < 1e-12);
    assert_eq!(f.iter().filter(|x| **x != 0.0).count(), 1);
    // errors, no panics
    let bad = |nodes: Vec<usize>, direction: [f64; 2], kind: LoadKind| NodalLoad {
        nodes,
        direction,
        kind,
        control: Control::Force,
        plate: false,
    };
    assert!(matches!(
        m.add_load(bad(vec![], [0.0, 1.0], LoadKind::Constant(1.0))),
        Err(Error::InvalidInput(_))
    ));
    assert!(m
        .add_load(bad(vec![1000], [0.0, 1.0], LoadKind::Constant(1.0)))
        .is_err());
    assert!(m
        .add_load(bad(vec![1], [0.0, 0.0], LoadKind::Constant(1.0)))
        .is_err());
    assert!(m
        .add_load(bad(vec![1], [f64::NAN, 1.0], LoadKind::Constant(1.0)))
        .is_err());
    assert!(m
        .add_load(bad(vec![1], [0.0, 1.0], LoadKind::Constant(f64::INFINITY)))
        .is_err());
    assert!(m
        .add_load(bad(
            vec![1],
            [0.0, 1.0],
            LoadKind::Ramp {
                increment: f64::NAN
            }
        ))
        .is_err());
    assert!(m.try_fix(100, 0).is_err() && m.try_fix(0, 2).is_err());
    m.fix(100, 0); // ignored, no panic
    assert!(m.set_state(&[0.0; 3], &[0.0; 3], 0).is_err());
    let mut d = vec![0.0; n];
    d[7] = f64::NAN;
    assert!(m.set_state(&d, &vec![0.0; n], 0).is_err());
    // set_state zeroes fixed DOFs and keeps free ones; loaded_displacement follows D
    let mut d = vec![1e-4; n];
    d[2 * tip[0] + 1] = -2e-4;
    m.set_state(&d, &vec![0.0; n], 7).unwrap();
    assert_eq!(m.step_count(), 7);
    assert_eq!(m.d()[0], 0.0);
    assert!((m.loaded_displacement() - 2e-4).abs() < 1e-18);
    assert_eq!(m.kinetic_energy(), 0.0);
    // constructor refusals
    let mesh = paper_mesh();
    assert!(Master::new(mesh.clone(), concrete(), 0.0).is_err());
    assert!(Master::new(mesh.clone(), concrete(), f64::NAN).is_err());
    let mut bad_mat = concrete();
    bad_mat.youngs_modulus = -1.0;
    assert!(Master::new(mesh.clone(), bad_mat, RHO).is_err());
    bad_mat = concrete();
    bad_mat.thickness = f64::INFINITY;
    assert!(Master::new(mesh, bad_mat, RHO).is_err());
}

#[test]
fn the_lead_load_alone_carries_its_observation() {
    // Control by an observation is the first load's (docs/physics.md §5.10): the lead load acts
    // as a force whose total is the controlled force, its magnitude the observation's ramp, and
    // the observation travels with it; a later load has no such control to give.
    let tip = [0.0, -1.0];
    let obs = Observation::Deflection {
        at: [1.0, 0.1],
        direction: tip,
    };
    let lead = |m: &Master, control: LeadControl| LeadLoad {
        nodes: m.mesh().nodes_in_box([1.0, 0.1, 1.0, 0.1], 1e-9),
        direction: [0.0, -2.0],
        kind: LoadKind::Ramp { increment: 1e-8 },
        control,
        plate: false,
    };
    let mut m = clamped(paper_mesh());
    m.add_lead_load(lead(&m, LeadControl::Observation(obs)))
        .unwrap();
    let other = NodalLoad {
        nodes: m.mesh().nodes_in_box([1.0, 0.2, 1.0, 0.2], 1e-9),
        direction: [1.0, 0.0],
        kind: LoadKind::Constant(5.0),
        control: Control::Force,
        plate: false,
    };
    m.add_load(other.clone()).unwrap();
    assert!(m.is_observation_controlled() && !m.is_displacement_controlled());
    assert_eq!(m.observation(), Some(&obs));
    assert_eq!(m.loads()[0].control, Control::Force);
    assert_eq!(m.loads()[0].direction, tip);
    assert!((m.load_magnitude(100) - 1e-6).abs() < 1e-18);
    m.set_controlled_force(250.0).unwrap();
    assert_eq!(m.force_magnitudes(100), vec![250.0, 5.0]);
    // the lead comes first: a master with a load refuses another lead
    assert!(matches!(
        m.add_lead_load(lead(&m, LeadControl::Force)),
        Err(Error::InvalidInput(msg)) if msg.contains("the lead load is the first")
    ));
    // a lead under force or displacement control is the load add_load adds
    for (c, lc) in [
        (Control::Force, LeadControl::Force),
        (Control::Displacement, LeadControl::Displacement),
    ] {
        let (mut a, mut b) = (clamped(paper_mesh()), clamped(paper_mesh()));
        let l = lead(&a, lc);
        a.add_lead_load(l.clone()).unwrap();
        b.add_load(NodalLoad {
            nodes: l.nodes,
            direction: l.direction,
            kind: l.kind,
            control: c,
            plate: false,
        })
        .unwrap();
        assert_eq!(a.loads(), b.loads());
        assert!(a.observation().is_none() && !a.is_observation_controlled());
        assert_eq!(a.force_magnitudes(100), b.force_magnitudes(100));
        assert_eq!(a.is_displacement_controlled(), c == Control::Displacement);
    }
}

#[test]
fn lumped_mass_of_paper_mesh() {
    let m = clamped(paper_mesh());
    let total: f64 = m.mass().iter().sum::<f64>() / 2.0;
    assert!((total - RHO * T * 0.2).abs() < 1e-9);
    // a node between two 0.05 elements in the interior gets 4 quarter-masses of 0.05² elements
    let k = m.mesh().nodes_in_box([0.5, 0.1, 0.5, 0.1], 1e-9)[0];
    assert!((m.mass()[2 * k] - RHO * T * 0.05 * 0.05).abs() < 1e-12);
}

/// Displacement control (docs/physics.md §5.9): a constant tip displacement on the paper's mesh
/// settles, under the default damping, to the reaction of the static solve; 1000 N gives
/// 1.10718573e-4 m in OpenSees on this mesh.
#[test]
fn prescribed_tip_displacement_settles_to_the_static_reaction() {
    let mut m = clamped(paper_mesh());
    let tip = m.mesh().nodes_in_box([1.0, 0.1, 1.0, 0.1], 1e-9);
    assert_eq!(tip.len(), 1);
    let dof = 2 * tip[0] + 1;
    let n = m.n_dofs();
    let mut f = vec![0.0; n];
    f[dof] = -1000.0;
    let u = static_solve(&m, &f);
    let u_tip = -u[dof];
    assert!(
        (u_tip - 1.10718573e-4).abs() < 1e-3 * 1.10718573e-4,
        "{u_tip}"
    );
    m.add_load(NodalLoad {
        nodes: tip.clone(),
        direction: [0.0, -1.0],
        kind: LoadKind::Constant(u_tip),
        control: Control::Displacement,
        plate: false,
    })
    .unwrap();
    assert!(m.is_displacement_controlled() && m.is_prescribed(dof));
    assert_eq!(m.d()[dof], -u_tip);
    let mut fext = vec![0.0; n];
    m.external_force(0, &mut fext);
    assert!(fext.iter().all(|&x| x == 0.0), "a displacement is no force");
    let dt = 0.9 * m.critical_time_step();
    let alpha = m.default_damping();
    for _ in 0..8000 {
        m.step(dt, alpha, &fext);
    }
    let r = m.reactions()[0];
    assert!((r - 1000.0).abs() < 1e-4 * 1000.0, "reaction {r}");
    assert_eq!(m.d()[dof], -u_tip, "the prescribed DOF moves exactly");
    // The rest of the field is the static one.
    let worst = (0..n)
        .map(|i| (m.d()[i] - u[i]).abs())
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-4 * u_tip, "field off by {worst:e}");
}

/// A ramp of prescribed displacement moves the DOF by exactly n × increment, and a
/// displacement control that cannot be honoured is refused.
#[test]
fn prescribed_displacement_ramp_and_refusals() {
    let mut m = clamped(paper_mesh());
    let tip = m.mesh().nodes_in_box([1.0, 0.1, 1.0, 0.1], 1e-9);
    let load = |nodes: Vec<usize>, direction: [f64; 2]| NodalLoad {
        nodes,
        direction,
        kind: LoadKind::Ramp { increment: 1e-8 },
        control: Control::Displacement,
        plate: false,
    };
    assert!(matches!(
        m.add_load(load(tip.clone(), [1.0, -1.0])),
        Err(Error::InvalidInput(msg)) if msg.contains("along x or y")
    ));
    let root = m.mesh().nodes_in_box([0.0, 0.0, 0.0, 0.0], 1e-9);
    assert!(matches!(
        m.add_load(load(root, [0.0, 1.0])),
        Err(Error::InvalidInput(msg)) if msg.contains("fixed by a support")
    ));
    assert!(matches!(
        m.add_load(load(vec![tip[0], tip[0]], [0.0, 1.0])),
        Err(Error::InvalidInput(msg)) if msg.contains("prescribed twice")
    ));
    m.add_load(load(tip.clone(), [2.0, 0.0])).unwrap();
    assert!(
        m.try_fix(tip[0], 0).is_err(),
        "a prescribed DOF cannot be fixed"
    );
    let f = vec![0.0; m.n_dofs()];
    let dt = 0.9 * m.critical_time_step();
    for _ in 0..7 {
        m.step(dt, 0.0, &f);
    }
    assert_eq!(m.d()[2 * tip[0]], 7.0 * 1e-8);
    assert!(m.reactions()[0] > 0.0, "pulling the tip needs a pull");
}
