//! PD engine physics tests: every check compares with an independent number (docs/physics.md values,
//! closed forms, or a brute-force count).

use pdnsm::pd::{
    BondFactor, BondLaw, Failure, Host, Kernel, NotchMode, ParticleSet, PdBody, PdParams, Precrack,
    Role, SurfaceCorrection, SurfaceReference,
};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn no_surface() -> PdParams {
    PdParams {
        surface_correction: SurfaceCorrection::None,
        ..PdParams::paper()
    }
}

/// Index of the particle with key (i, j).
fn at(body: &PdBody, i: i64, j: i64) -> usize {
    body.keys()
        .iter()
        .position(|k| *k == [i, j])
        .expect("particle")
}

#[test]
fn micromodulus_matches_paper_and_table() {
    // docs/physics.md §1.3: 1.27656e18 N/m^5 (Huang, areal); constant 2.91784e17; conical 1.16714e18.
    let p = PdParams::paper();
    assert!(
        rel(p.micromodulus_areal(), 1.27656e18) < 1e-5,
        "{}",
        p.micromodulus_areal()
    );
    let c = PdParams {
        kernel: Kernel::Constant,
        ..PdParams::paper()
    };
    assert!(rel(c.micromodulus_areal(), 2.91784e17) < 1e-5);
    let k = PdParams {
        kernel: Kernel::Conical,
        ..PdParams::paper()
    };
    assert!(rel(k.micromodulus_areal(), 1.16714e18) < 1e-5);
    // §3 item 1: λ = 9.0234e16 with Δt = 1.
    assert!(
        rel(p.adr_density(), 9.0234e16) < 1e-4,
        "{}",
        p.adr_density()
    );
    // Given micromodulus wins.
    let g = PdParams {
        micromodulus: Some(1.277e18),
        ..PdParams::paper()
    };
    assert_eq!(g.micromodulus_areal(), 1.277e18);
}

#[test]
fn critical_stretch_from_fracture_energy() {
    // docs/physics.md §1.4: G_f = 100 N/m gives 1.20e-3 (Huang), 1.03e-3 (constant), 1.15e-3 (conical);
    // and the closed forms sqrt(64πG0/(105Eδ)) etc.
    let e = 22e9;
    let d = 0.006;
    let pi = std::f64::consts::PI;
    for (kernel, closed, rounded) in [
        (
            Kernel::Huang,
            (64.0 * pi * 100.0 / (105.0 * e * d)).sqrt(),
            1.20e-3,
        ),
        (
            Kernel::Constant,
            (4.0 * pi * 100.0 / (9.0 * e * d)).sqrt(),
            1.03e-3,
        ),
        (
            Kernel::Conical,
            (5.0 * pi * 100.0 / (9.0 * e * d)).sqrt(),
            1.15e-3,
        ),
    ] {
        let p = PdParams {
            kernel,
            bond_law: BondLaw::Brittle(Failure::FractureEnergy(100.0)),
            ..PdParams::paper()
        };
        let s0 = p.critical_stretch();
        assert!(rel(s0, closed) < 1e-12, "{kernel:?}: {s0} vs {closed}");
        assert!(rel(s0, rounded) < 5e-3, "{kernel:?}: {s0} vs {rounded}");
    }
    // The paper's s0 = 8e-5 implies G0 = 0.441 N/m with the Huang kernel.
    let p = PdParams {
        bond_law: BondLaw::Brittle(Failure::FractureEnergy(0.441)),
        ..PdParams::paper()
    };
    assert!(rel(p.critical_stretch(), 8e-5) < 2e-3);
}

#[test]
fn validate_refuses_bad_parameters() {
    assert!(PdParams::paper().validate().is_ok());
    assert!(PdParams {
        poissons_ratio: 0.25,
        ..PdParams::paper()
    }
    .validate()
    .is_err());
    assert!(PdParams {
        spacing: -1.0,
        ..PdParams::paper()
    }
    .validate()
    .is_err());
    assert!(PdParams {
        horizon: 0.001,
        ..PdParams::paper()
    }
    .validate()
    .is_err());
    assert!(PdParams {
        bond_law: BondLaw::Brittle(Failure::CriticalStretch(f64::NAN)),
        ..PdParams::paper()
    }
    .validate()
    .is_err());
    let bad = PdParams {
        micromodulus: Some(0.0),
        ..PdParams::paper()
    };
    assert!(PdBody::new(ParticleSet::grid_block(3, 3, 0.002, [0.0; 2]), &bad, &[]).is_err());
}

#[test]
fn stencil_has_14_unique_bonds_per_bulk_particle() {
    // §1.3: 28 neighbours within 3dx, 4 at exactly δ have g = 0 with Huang (24 carry force);
    // constant kernel keeps all 28 (docs/design.md §4.1: 14 unique pairs per bulk particle).
    let n = 40;
    let c = PdParams {
        kernel: Kernel::Constant,
        surface_correction: SurfaceCorrection::None,
        ..PdParams::paper()
    };
    let body = PdBody::new(ParticleSet::grid_block(n, n, 0.002, [0.0; 2]), &c, &[]).unwrap();
    // Brute force: pairs within 3dx on an n×n grid.
    let mut count = 0usize;
    for a in -3i64..=3 {
        for b in -3i64..=3 {
            if (a, b) > (0, 0) && a * a + b * b <= 9 {
                count +=
                    (n as i64 - a.abs()).max(0) as usize * (n as i64 - b.abs()).max(0) as usize;
            }
        }
    }
    assert_eq!(body.n_bonds(), count);
    let h = PdBody::new(
        ParticleSet::grid_block(n, n, 0.002, [0.0; 2]),
        &no_surface(),
        &[],
    )
    .unwrap();
    let exact_delta = 2 * (n - 3) * n; // offsets (3,0) and (0,3)
    assert_eq!(h.n_bonds(), count - exact_delta);
}

#[test]
fn bulk_energy_density_under_uniaxial_strain() {
    // docs/physics.md §1.3/§2.2: W_PD ≈ 12,500 J/m³ at u = (1e-3 x, 0) (classical 12,375, ratio 1.0101).
    let mut body = PdBody::new(
        ParticleSet::grid_block(21, 21, 0.002, [0.0; 2]),
        &PdParams::paper(),
        &[],
    )
    .unwrap();
    body.initialize_free(&|x| [1e-3 * x[0], 0.0]);
    let w = body.strain_energy_density()[at(&body, 10, 10)];
    assert!(rel(w, 12_500.0) < 0.01, "W = {w}");
    assert!(rel(w / 12_375.0, 1.0101) < 1e-3, "ratio {}", w / 12_375.0);
    // Classical reference: the bulk factor 0.9900 corrects it to the classical value.
    let cl = PdParams {
        surface_correction: SurfaceCorrection::Energy {
            reference: SurfaceReference::Classical,
            combination: BondFactor::Mo14,
        },
        ..PdParams::paper()
    };
    let mut body = PdBody::new(ParticleSet::grid_block(21, 21, 0.002, [0.0; 2]), &cl, &[]).unwrap();
    let h = body.surface_factors()[at(&body, 10, 10)];
    assert!(
        rel(h[0], 0.9900) < 1e-3 && rel(h[1], 0.9900) < 1e-3,
        "{h:?}"
    );
    body.initialize_free(&|x| [1e-3 * x[0], 0.0]);
    let w = body.strain_energy_density()[at(&body, 10, 10)];
    assert!(rel(w, 12_375.0) < 1e-3, "W = {w}");
}

#[test]
fn surface_correction_factors_match_table() {
    // docs/physics.md §2.2 table (Huang, free surface parallel to x, w∞ = bulk PD).
    let (nx, ny) = (31, 20);
    let body = PdBody::new(
        ParticleSet::grid_block(nx, ny, 0.002, [0.0; 2]),
        &PdParams::paper(),
        &[],
    )
    .unwrap();
    let h = body.surface_factors();
    let expect = [(1.2699, 2.0000), (1.0097, 1.3227), (1.0, 1.0), (1.0, 1.0)];
    for (row, (hx, hy)) in expect.iter().enumerate() {
        // top surface (j = ny-1-row) and bottom surface (j = row), mid column
        for j in [ny as i64 - 1 - row as i64, row as i64] {
            let v = h[at(&body, 15, j)];
            assert!(
                (v[0] - hx).abs() < 1e-3 && (v[1] - hy).abs() < 1e-3,
                "row {row}: {v:?}"
            );
        }
    }
    // By symmetry, a surface parallel to y swaps the two factors.
    let v = h[at(&body, 0, 10)];
    assert!(
        (v[0] - 2.0).abs() < 1e-3 && (v[1] - 1.2699).abs() < 1e-3,
        "{v:?}"
    );
}

/// Deterministic pseudo-random numbers in [-1, 1).
fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

#[test]
fn rigid_motions_give_no_force_and_newton_third_law_holds() {
    let params = PdParams::paper();
    let mut body = PdBody::new(
        ParticleSet::grid_block(25, 18, 0.002, [0.1, -0.3]),
        &params,
        &[],
    )
    .unwrap();
    // Reference force scale: a uniform strain 1e-5.
    body.initialize_free(&|x| [1e-5 * x[0], 0.0]);
    body.compute_forces();
    let scale = body
        .force_densities()
        .iter()
        .map(|b| b[0].hypot(b[1]))
        .fold(0.0, f64::max);
    assert!(scale > 0.0);
    // Translation.
    body.initialize_free(&|_| [3e-4, -1e-4]);
    body.compute_forces();
    let m = body
        .force_densities()
        .iter()
        .map(|b| b[0].hypot(b[1]))
        .fold(0.0, f64::max);
    assert!(m < 1e-9 * scale, "translation: {m} vs {scale}");
    // Small rotation θ = 1e-5 about (0.13, -0.28): the exact rotation keeps every bond length.
    let th: f64 = 1e-5;
    let (c, s) = (th.cos(), th.sin());
    body.initialize_free(&|x| {
        let r = [x[0] - 0.13, x[1] + 0.28];
        [c * r[0] - s * r[1] - r[0], s * r[0] + c * r[1] - r[1]]
    });
    body.compute_forces();
    let m = body
        .force_densities()
        .iter()
        .map(|b| b[0].hypot(b[1]))
        .fold(0.0, f64::max);
    assert!(m < 1e-6 * scale, "rotation: {m} vs {scale}");
    // Newton's third law for a random field.
    let mut seed = 7u64;
    let mut field = Vec::new();
    for _ in 0..body.n_particles() {
        field.push([1e-5 * lcg(&mut seed), 1e-5 * lcg(&mut seed)]);
    }
    let keys: Vec<[i64; 2]> = body.keys().to_vec();
    let origin = [0.1, -0.3];
    body.initialize_free(&|x| {
        let i = ((x[0] - origin[0]) / 0.002 - 0.5).round() as i64;
        let j = ((x[1] - origin[1]) / 0.002 - 0.5).round() as i64;
        field[keys.iter().position(|k| *k == [i, j]).unwrap()]
    });
    body.compute_forces();
    let sum = body.internal_force_sum();
    let abs = body.internal_force_abs_sum();
    assert!(abs > 0.0);
    assert!(
        sum[0].abs() / abs < 1e-12 && sum[1].abs() / abs < 1e-12,
        "{sum:?} vs {abs}"
    );
}

#[test]
fn broken_bond_never_carries_force_again() {
    // Two particles, one bond along x (|ξ| = dx). Constant kernel so the bond carries force.
    let p = PdParams {
        kernel: Kernel::Constant,
        surface_correction: SurfaceCorrection::None,
        ..PdParams::paper()
    };
    let mut body = PdBody::new(ParticleSet::grid_block(2, 1, 0.002, [0.0; 2]), &p, &[]).unwrap();
    assert_eq!(body.n_bonds(), 1);
    let dx = 0.002;
    // Below s0: force = c0 β A s (on particle 0 towards +x): analytic check.
    let s = 0.5 * p.critical_stretch();
    body.initialize_free(&|x| if x[0] > dx { [s * dx, 0.0] } else { [0.0, 0.0] });
    assert_eq!(body.compute_forces(), 0);
    let b = body.force_densities();
    let expect = p.micromodulus_areal() * dx * dx * s; // c0 β A s, β = 1, e = (1, 0)
    assert!(
        rel(b[0][0], expect) < 1e-9 && rel(-b[1][0], b[0][0]) < 1e-15,
        "{b:?} {expect}"
    );
    // Beyond s0: breaks in this pass, carries no force already.
    let s = 1.01 * p.critical_stretch();
    body.initialize_free(&|x| if x[0] > dx { [s * dx, 0.0] } else { [0.0, 0.0] });
    assert_eq!(body.compute_forces(), 1);
    assert_eq!(body.force_densities(), vec![[0.0; 2]; 2]);
    assert_eq!(body.broken_bonds(), 1);
    // Back to a small stretch, and compression: still no force, still broken.
    for s in [0.1 * p.critical_stretch(), -1e-3, 0.0] {
        body.initialize_free(&|x| {
            if x[0] > dx {
                [s * dx, 1e-7]
            } else {
                [0.0, 0.0]
            }
        });
        assert_eq!(body.compute_forces(), 0);
        assert_eq!(body.force_densities(), vec![[0.0; 2]; 2]);
        assert!(!body.bond_alive(0, 1));
    }
    assert_eq!(body.broken_bonds(), 1);
    assert_eq!(body.damage(), vec![1.0, 1.0]);
    // ADR iterations do not revive it.
    body.iterate(5);
    assert_eq!(body.force_densities(), vec![[0.0; 2]; 2]);
}

#[test]
fn unbreakable_boundary_bonds_option() {
    // A free particle bonded to a fixed one: with boundary_bonds_breakable = false it never breaks.
    let mut set = ParticleSet::grid_block(2, 1, 0.002, [0.0; 2]);
    set.role[0] = Role::Fixed;
    for breakable in [true, false] {
        let p = PdParams {
            kernel: Kernel::Constant,
            surface_correction: SurfaceCorrection::None,
            boundary_bonds_breakable: breakable,
            ..PdParams::paper()
        };
        let mut body = PdBody::new(set.clone(), &p, &[]).unwrap();
        body.set_prescribed(0, [-1e-5, 0.0]);
        body.initialize_free(&|_| [1e-5, 0.0]); // stretch 1e-2 ≫ s0
        let n = body.compute_forces();
        assert_eq!(n, if breakable { 1 } else { 0 });
        assert_eq!(body.bond_alive(0, 1), !breakable);
    }
}

/// The paper's case II substructure (docs/physics.md §8.1–8.2): 4 region elements, clamp layer on the
/// left, embedded layer on the right, notch 50 mm deep at x = 11 mm, 2 mm wide.
fn case2(notch: NotchMode) -> (ParticleSet, PdBody) {
    let region: Vec<[[f64; 2]; 4]> = (0..4)
        .map(|k| {
            let (y0, y1) = (0.05 * k as f64, 0.05 * (k + 1) as f64);
            [[0.0, y0], [0.1, y0], [0.1, y1], [0.0, y1]]
        })
        .collect();
    let mut hosts = Vec::new();
    for k in 0..4 {
        let (y0, y1) = (0.05 * k as f64, 0.05 * (k + 1) as f64);
        hosts.push(Host {
            quad: [[0.1, y0], [0.15, y0], [0.15, y1], [0.1, y1]],
            role: Role::Embedded,
            id: k,
        });
        hosts.push(Host {
            quad: [[-0.05, y0], [0.0, y0], [0.0, y1], [-0.05, y1]],
            role: Role::Fixed,
            id: 100 + k,
        });
    }
    let crack = [Precrack {
        from: [0.011, 0.2],
        to: [0.011, 0.15],
        width: 0.002,
    }];
    let set = ParticleSet::build(0.002, 0.006, [0.0, 0.0], &region, &hosts, &crack).unwrap();
    let p = PdParams {
        notch,
        ..PdParams::paper()
    };
    let body = PdBody::new(set.clone(), &p, &crack).unwrap();
    (set, body)
}

#[test]
fn case2_particles_and_precrack_cut_match_brute_force() {
    let (set, body) = case2(NotchMode::Cut);
    // §8.1–8.2: 4975 free, 300 fixed, 300 embedded.
    let count = |r: Role| set.role.iter().filter(|&&x| x == r).count();
    assert_eq!(count(Role::Free), 4975);
    assert_eq!(count(Role::Fixed), 300);
    assert_eq!(count(Role::Embedded), 300);
    // Embedded hosts and natural coordinates: x = 0.101 is ξ = (2·0.101 − 0.25)/0.05 = −0.96.
    let e = (0..set.x.len())
        .find(|&p| set.role[p] == Role::Embedded && (set.x[p][0] - 0.101).abs() < 1e-9)
        .unwrap();
    assert!((set.natural[e][0] + 0.96).abs() < 1e-9);
    // Brute force O(N²): pairs with |ξ| < δ (Huang: |ξ| = δ carries nothing), not both non-free,
    // and the §8.2 rule: the segment crosses x = 0.010 or x = 0.012 at y > 0.15.
    let n = set.x.len();
    let (mut bonds, mut cut) = (0usize, 0usize);
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (set.x[i], set.x[j]);
            let d = (b[0] - a[0]).hypot(b[1] - a[1]);
            if d >= 0.006 * (1.0 - 1e-9) || (set.role[i] != Role::Free && set.role[j] != Role::Free)
            {
                continue;
            }
            bonds += 1;
            let crosses = |xc: f64| {
                if (a[0] - xc) * (b[0] - xc) >= 0.0 {
                    return false;
                }
                let y = a[1] + (xc - a[0]) / (b[0] - a[0]) * (b[1] - a[1]);
                y > 0.15
            };
            if crosses(0.010) || crosses(0.012) {
                cut += 1;
            }
        }
    }
    assert_eq!(body.n_bonds(), bonds);
    assert!(cut > 0);
    assert_eq!(body.precut_bonds(), cut);
    assert_eq!(body.broken_bonds(), 0);
    // Every pre-cut pair is one of the brute-force crossing pairs (not only the same count).
    for [i, j] in body.precut_pairs() {
        let (a, b) = (set.x[i], set.x[j]);
        let hit = |xc: f64| {
            (a[0] - xc) * (b[0] - xc) < 0.0
                && a[1] + (xc - a[0]) / (b[0] - a[0]) * (b[1] - a[1]) > 0.15
        };
        assert!(hit(0.010) || hit(0.012), "{a:?} {b:?}");
    }
    // Damage at the notch tip is > 0 at t = 0 (§1.5), zero far away.
    let d = body.damage();
    let tip = (0..n)
        .find(|&p| (set.x[p][0] - 0.009).abs() < 1e-9 && (set.x[p][1] - 0.175).abs() < 1e-9)
        .unwrap();
    let far = (0..n)
        .find(|&p| (set.x[p][0] - 0.061).abs() < 1e-9 && (set.x[p][1] - 0.101).abs() < 1e-9)
        .unwrap();
    assert!(d[tip] > 0.2, "{}", d[tip]);
    assert_eq!(d[far], 0.0);
    // Removal-only keeps all bonds.
    let (_, body2) = case2(NotchMode::RemovalOnly);
    assert_eq!(body2.precut_bonds(), 0);
    assert_eq!(body2.n_bonds(), bonds);
}

#[test]
fn boundary_stiffness_matches_finite_difference() {
    // k_i of §5.6 is the linearisation of the boundary force: F(u + h) − F(u) ≈ −k h.
    let (_, mut body) = case2(NotchMode::Cut);
    let e = (0..body.n_particles())
        .find(|&p| body.roles()[p] == Role::Embedded)
        .unwrap();
    let k = body.boundary_stiffness()[e];
    assert!(k[0] > 0.0 && k[2] > 0.0);
    let h = 1e-9;
    body.compute_forces();
    for (dir, kk) in [(0usize, [k[0], k[1]]), (1, [k[1], k[2]])] {
        let mut u = [0.0; 2];
        u[dir] = h;
        body.set_prescribed(e, u);
        body.iterate(0);
        body.compute_forces();
        let f = body.force_densities()[e];
        let vol = 0.002 * 0.002 * 0.2;
        for c in 0..2 {
            let fd = -f[c] * vol / h;
            assert!(
                (fd - kk[c]).abs() <= 1e-5 * k[0],
                "dir {dir} comp {c}: {fd} vs {}",
                kk[c]
            );
        }
    }
    let free = (0..body.n_particles())
        .find(|&p| body.roles()[p] == Role::Free)
        .unwrap();
    assert_eq!(body.boundary_stiffness()[free], [0.0; 3]);
}

#[test]
fn adr_converges_to_uniform_strain_on_50x100_block() {
    // Free 50×100 block inside a ring of 8 embedded host elements that impose a uniform strain
    // (ε_xx, ε_yy, γ_xy): every free particle has a complete family, so the exact answer is the
    // uniform field itself. ADR starts from rest.
    let region = [[[0.0, 0.0], [0.1, 0.0], [0.1, 0.2], [0.0, 0.2]]];
    let mut hosts = Vec::new();
    let xs = [-0.05, 0.0, 0.1, 0.15];
    let ys = [-0.05, 0.0, 0.2, 0.25];
    for a in 0..3 {
        for b in 0..3 {
            if a == 1 && b == 1 {
                continue;
            }
            let (x0, x1, y0, y1) = (xs[a], xs[a + 1], ys[b], ys[b + 1]);
            hosts.push(Host {
                quad: [[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
                role: Role::Embedded,
                id: hosts.len(),
            });
        }
    }
    let set = ParticleSet::build(0.002, 0.006, [0.0, 0.0], &region, &hosts, &[]).unwrap();
    assert_eq!(set.role.iter().filter(|&&r| r == Role::Free).count(), 5000);
    // The collars start displaced against a body at rest: the first stretches exceed s0 = 8e-5,
    // so this convergence test uses unbreakable bonds.
    let params = PdParams {
        bond_law: BondLaw::Brittle(Failure::CriticalStretch(1.0)),
        ..PdParams::paper()
    };
    let mut body = PdBody::new(set, &params, &[]).unwrap();
    let (exx, eyy, gxy) = (2e-5, -1e-5, 8e-6);
    let exact = |x: [f64; 2]| [exx * x[0] + 0.5 * gxy * x[1], 0.5 * gxy * x[0] + eyy * x[1]];
    for p in 0..body.n_particles() {
        if body.roles()[p] != Role::Free {
            body.set_prescribed(p, exact(body.positions()[p]));
        }
    }
    let stats = body.iterate_to_tolerance(1e-8, 60_000);
    assert_eq!(stats.newly_broken, 0);
    let u = body.displacements();
    // Interior strains by central differences over 10 cells, ≥ 10 cells from every edge.
    let mut worst = 0.0f64;
    for j in (10..90).step_by(7) {
        for i in (10..40).step_by(5) {
            let (a, b) = (at(&body, i - 5, j), at(&body, i + 5, j));
            let (c, d) = (at(&body, i, j - 5), at(&body, i, j + 5));
            let h = 10.0 * 0.002;
            let e_xx = (u[b][0] - u[a][0]) / h;
            let e_yy = (u[d][1] - u[c][1]) / h;
            let g_xy = (u[d][0] - u[c][0]) / h + (u[b][1] - u[a][1]) / h;
            worst = worst
                .max(rel(e_xx, exx))
                .max(rel(e_yy, eyy))
                .max(rel(g_xy, gxy));
        }
    }
    eprintln!(
        "ADR: {} iterations, residual {:.3e}, worst strain error {worst:.2e}",
        stats.iterations, stats.residual
    );
    assert!(stats.iterations < 60_000, "did not converge");
    assert!(
        worst < 0.01,
        "strain off by {worst} after {} iterations",
        stats.iterations
    );
}

#[test]
fn results_do_not_depend_on_thread_count() {
    // Large enough for the parallel path; with breakage and ADR damping.
    let run = |threads: usize| {
        let team = pdnsm::par::Team::new(threads).unwrap();
        team.install(|| {
            let mut set = ParticleSet::grid_block(140, 130, 0.002, [0.0; 2]);
            for p in 0..set.x.len() {
                if set.key[p][0] < 3 || set.key[p][0] >= 137 {
                    set.role[p] = Role::Embedded;
                }
            }
            let mut body = PdBody::new(set, &PdParams::paper(), &[]).unwrap();
            for p in 0..body.n_particles() {
                if body.roles()[p] != Role::Free {
                    let x = body.positions()[p];
                    let y2 = (x[1] - 0.13) * (x[1] - 0.13);
                    body.set_prescribed(
                        p,
                        [
                            if x[0] > 0.1 {
                                2e-4 * (1.0 + 100.0 * y2)
                            } else {
                                0.0
                            },
                            1e-6,
                        ],
                    );
                }
            }
            let mut st = body.iterate(40);
            st.newly_broken += body.iterate(40).newly_broken;
            (body.state_vectors(), st, body.broken_bonds())
        })
    };
    let (a, sa, na) = run(1);
    let (b, sb, nb) = run(2);
    assert!(na > 0, "the test must break bonds");
    assert_eq!(na, nb);
    assert_eq!(sa.damping.to_bits(), sb.damping.to_bits());
    assert_eq!(a, b); // PartialEq on f64 vectors: bitwise equal values (no NaN here)
}

#[test]
fn checkpoint_and_transfer_state() {
    let (_, mut body) = case2(NotchMode::Cut);
    for p in 0..body.n_particles() {
        if body.roles()[p] == Role::Embedded {
            body.set_prescribed(p, [3e-4, 0.0]);
        }
    }
    body.iterate(30);
    assert!(body.broken_bonds() > 0);
    let s = body.state_vectors();
    let mut other = body.clone();
    other.iterate(20);
    other.restore_state(&s).unwrap();
    assert_eq!(other.state_vectors(), s);
    assert_eq!(other.broken_bonds(), body.broken_bonds());
    // Continuing from the restored state reproduces the original continuation.
    body.iterate(7);
    other.iterate(7);
    assert_eq!(other.state_vectors(), body.state_vectors());
    // Transfer into a freshly built identical body.
    let (_, mut fresh) = case2(NotchMode::Cut);
    fresh.initialize_free(&|_| [0.0, 0.0]);
    fresh.transfer_state_from(&body);
    assert_eq!(fresh.broken_bonds(), body.broken_bonds());
    assert_eq!(fresh.damage(), body.damage());
    assert_eq!(fresh.displacements(), body.displacements());
    // A bad state is refused.
    let mut bad = s.clone();
    bad.velocities.pop();
    assert!(body.restore_state(&bad).is_err());
    assert!(body.set_external_forces(&[[0.0; 2]; 3]).is_err());
}

#[test]
fn bond_force_matches_direct_formula_over_stretch_range() {
    // f = c s e with s = (l − L)/L and e = d/l evaluated directly (sqrt) for a diagonal bond
    // (offset (2, 1)), across the series range and beyond it (exact fallback), tension and compression.
    let p = PdParams {
        kernel: Kernel::Constant,
        surface_correction: SurfaceCorrection::None,
        bond_law: BondLaw::Brittle(Failure::CriticalStretch(10.0)),
        ..PdParams::paper()
    };
    let mut set = ParticleSet::grid_block(3, 2, 0.002, [0.0; 2]);
    // keep particles (0,0) and (2,1) only
    let keep: Vec<usize> = (0..set.x.len())
        .filter(|&k| set.key[k] == [0, 0] || set.key[k] == [2, 1])
        .collect();
    set = ParticleSet {
        x: keep.iter().map(|&k| set.x[k]).collect(),
        key: keep.iter().map(|&k| set.key[k]).collect(),
        role: keep.iter().map(|&k| set.role[k]).collect(),
        host: keep.iter().map(|&k| set.host[k]).collect(),
        natural: keep.iter().map(|&k| set.natural[k]).collect(),
    };
    let mut body = PdBody::new(set, &p, &[]).unwrap();
    assert_eq!(body.n_bonds(), 1);
    let xi: [f64; 2] = [0.004, 0.002];
    let len = (xi[0] * xi[0] + xi[1] * xi[1]).sqrt();
    for (s, rot) in [
        (1e-7, 0.0),
        (3e-5, 1e-4),
        (-2e-4, -3e-4),
        (9e-4, 0.0),
        (3e-3, 2e-3),
        (-5e-3, 0.0),
    ] {
        let eta = [xi[0] * s - xi[1] * rot, xi[1] * s + xi[0] * rot];
        body.initialize_free(&|x| if x[0] > 0.003 { eta } else { [0.0, 0.0] });
        body.compute_forces();
        let d = [xi[0] + eta[0], xi[1] + eta[1]];
        let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
        // s = (l − L)/L, written as (l² − L²)/(L (l + L)) to avoid cancellation at tiny stretch.
        let st = (2.0 * (xi[0] * eta[0] + xi[1] * eta[1]) + eta[0] * eta[0] + eta[1] * eta[1])
            / (len * (l + len));
        let c = p.micromodulus_areal() * p.beta(len) * 0.002 * 0.002;
        let expect = [c * st * d[0] / l, c * st * d[1] / l];
        let b = body.force_densities()[0];
        for k in 0..2 {
            assert!(
                (b[k] - expect[k]).abs() <= 1e-13 * expect[k].abs(),
                "s {s}: {b:?} vs {expect:?}"
            );
        }
    }
}
