//! Tests of regions with held components (docs/physics.md §5.11).

use crate::pd::body::PdBody;
use crate::pd::held::{HOLD_X, HOLD_Y};
use crate::pd::params::Role;

mod region {
    use super::*;
    use crate::pd::equilibrium::CondensedRegion;
    use crate::pd::equilibrium::{linear_held_reactions, Columns, EquilibriumSolver};
    use crate::pd::test_util::{collared, corner_basis, embedded_nodal_forces, prescribe_basis};
    use crate::pd::{BondLaw, Failure, PdParams};

    #[test]
    fn a_region_with_held_particles_on_a_column_is_the_direct_solve_and_its_reactions() {
        // A collared block embedded on four corner nodes (slots 0–3), its middle particles
        // held in y on a fifth node (slot 4, a load point of the master inside the region).
        // G D written into the body is the direct solve with the same prescribed and held
        // values; −S D is the bond force on the columns (Nᵀ f on the embedded particles, the
        // held particles' bond forces on slot 4); S is symmetric.
        let params = PdParams {
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(1.0)),
            ..PdParams::paper()
        };
        let mut body = collared(14, 10, 3, &params);
        let basis = corner_basis(&body);
        let xc = {
            let x = body.positions();
            let n = x.len() as f64;
            [
                x.iter().map(|p| p[0]).sum::<f64>() / n,
                x.iter().map(|p| p[1]).sum::<f64>() / n,
            ]
        };
        let held: Vec<usize> = (0..body.n_particles())
            .filter(|&p| body.roles()[p] == Role::Free)
            .filter(|&p| {
                let x = body.positions()[p];
                (x[0] - xc[0]).hypot(x[1] - xc[1]) <= 3.0 * params.spacing
            })
            .collect();
        assert!(held.len() > 10);
        for &p in &held {
            body.hold(p, HOLD_Y, [0.0; 2]).unwrap();
        }
        let cols: Vec<(usize, usize, usize, f64)> = held.iter().map(|&p| (p, 1, 9, 1.0)).collect();
        let region = CondensedRegion::new(
            &mut body,
            Columns {
                n_nodes: 5,
                basis: basis.clone(),
                held: cols,
                ..Columns::default()
            },
            &crate::pd::RegionLog::default(),
        )
        .unwrap();
        let h = 0.02;
        let d = [
            0.0,
            0.0,
            2e-4 * h,
            -1e-5 * h,
            -1e-4 * h,
            3e-5 * h,
            1e-5 * h,
            0.0,
            0.0,
            -4e-5 * h,
        ];
        let mut a = body.clone();
        region.write(&mut a, &d);
        let mut b = body.clone();
        prescribe_basis(&mut b, &basis, &d);
        prescribe_basis(&mut a, &basis, &d);
        for &p in &held {
            b.set_held(p, [0.0, d[9]]).unwrap();
        }
        let eq = EquilibriumSolver::new(&b).unwrap();
        eq.solve(&mut b).unwrap();
        let (ua, ub) = (a.displacements(), b.displacements());
        let scale = ub
            .iter()
            .map(|v| v[0].abs().max(v[1].abs()))
            .fold(0.0, f64::max);
        let du = (0..ua.len())
            .map(|p| (ua[p][0] - ub[p][0]).abs().max((ua[p][1] - ub[p][1]).abs()))
            .fold(0.0, f64::max)
            / scale;
        // −S D against the bond forces of the solution.
        let mut f = embedded_nodal_forces(&eq, &b, &basis, 10);
        let r = linear_held_reactions(&b).unwrap();
        for &p in &held {
            f[9] -= r[p][1];
        }
        let mut sd = [0.0; 10];
        region.add_boundary_forces(&d, &mut sd);
        let fmax = f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let df = f
            .iter()
            .zip(&sd)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
            / fmax;
        let smax = (0..10)
            .flat_map(|i| (0..10).map(move |j| (i, j)))
            .map(|(i, j)| region.s(i, j).abs())
            .fold(0.0, f64::max);
        let asym = (0..10)
            .flat_map(|i| (0..10).map(move |j| (i, j)))
            .map(|(i, j)| (region.s(i, j) - region.s(j, i)).abs())
            .fold(0.0, f64::max)
            / smax;
        eprintln!("held column in an embedded region: u {du:.2e}, −S D {df:.2e}, asym {asym:.2e}");
        assert!(du < 1e-11, "{du}");
        assert!(df < 1e-9, "{df}");
        assert!(asym < 1e-9, "{asym}");
        assert!(region.s(9, 9) > 0.0);
        for &p in &held {
            assert_eq!(ua[p][1], d[9]);
        }
    }
}

mod softening {
    use super::*;
    use crate::pd::equilibrium::EquilibriumSolver;
    use crate::pd::equilibrium::{Columns, CondensedRegion, SECANT_MAX_ROUNDS, SECANT_TOL};
    use crate::pd::particles::ParticleSet;
    use crate::pd::{BondLaw, PdParams};

    #[test]
    fn a_softening_region_with_a_held_column_is_the_bodys_secant_solve() {
        // Full PD's quasi-static region under displacement control with softening bonds: a
        // notched strip pulled by its held right column past the elastic limit. The region's
        // secant rounds (a fresh condensation per round, held column included) reach the state
        // of the body's own secant solve with the same held displacement (docs/physics.md
        // §1.7, §5.11).
        let params = PdParams {
            bond_law: BondLaw::Bilinear {
                tensile_strength: 2.2e6,
                fracture_energy: 2.0,
            },
            ..PdParams::paper()
        };
        let mut set = ParticleSet::grid_block(30, 12, params.spacing, [0.0; 2]);
        for p in 0..set.x.len() {
            if set.key[p][0] < 3 {
                set.role[p] = Role::Fixed;
            }
        }
        let right: Vec<usize> = (0..set.x.len()).filter(|&p| set.key[p][0] == 29).collect();
        let mut body = PdBody::new(set, &params, &[]).unwrap();
        for &p in &right {
            body.hold(p, HOLD_X, [0.0; 2]).unwrap();
        }
        let mut own = body.clone();
        let cols: Vec<(usize, usize, usize, f64)> = right.iter().map(|&p| (p, 0, 0, 1.0)).collect();
        let zero = vec![vec![[0.0; 2]; body.n_particles()]];
        let mut region = CondensedRegion::new(
            &mut body,
            Columns {
                held: cols,
                loads: zero,
                ..Columns::default()
            },
            &crate::pd::RegionLog::default(),
        )
        .unwrap();
        // 1.6 × the elastic limit over the free length: the bonds soften, none breaks at s1.
        let g = 1.6 * params.critical_stretch() * 27.0 * params.spacing;
        let mut rounds = 0;
        loop {
            let (raised, broken, largest) = region.soften(&mut body, &[g]).unwrap();
            rounds += 1;
            if raised + broken == 0 || largest <= SECANT_TOL {
                break;
            }
            assert!(rounds < SECANT_MAX_ROUNDS);
        }
        region.write(&mut body, &[g]);
        for &p in &right {
            own.set_held_component(p, 0, g).unwrap();
        }
        let mut solver = EquilibriumSolver::new(&own).unwrap();
        let st = solver
            .solve_secant(&mut own, SECANT_TOL, SECANT_MAX_ROUNDS)
            .unwrap();
        assert!(st.converged && st.raised > 0, "{st:?}");
        let (ua, ub) = (body.displacements(), own.displacements());
        let diff = (0..ua.len())
            .map(|p| (ua[p][0] - ub[p][0]).abs().max((ua[p][1] - ub[p][1]).abs()))
            .fold(0.0, f64::max)
            / g;
        eprintln!(
            "softening held column: {rounds} region rounds, {} own iterations, diff {diff:.2e}",
            st.iterations
        );
        assert!(rounds > 1);
        assert!(diff < 1e-5, "{diff}");
    }
}
