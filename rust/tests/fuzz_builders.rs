//! Property tests (fuzzing) of the builders on hostile input (issue 7): the master mesh
//! (`Mesh::new`, `Mesh::grid`), the particle grid (`ParticleSet::build`), pre-cracks and the PD
//! body (`PdBody::new`), and the coupled model (`Model::new`, `Model::restore`). The property is
//! the same everywhere: `Ok` or `Err` with a message, never a panic (proptest counts a panic as a
//! failure), in bounded time and memory (sizes are drawn small, huge requests must be refused).
//!
//! The number of cases per property is `PROPTEST_CASES` (default 1024 here): the README's test
//! command (.ci/test.sh) runs 256, the full tier (.ci/full.sh) 768 more (proptest draws fresh
//! cases every run). The time of a run varies with the cases drawn: 21-169 s for 1024 on the
//! CI machine kind.
//! Failing inputs found while writing these are pinned in `regressions()` below and in
//! `tests/fuzz_corpus/`.

use pdnsm::coupling::model::{pd_memory_estimate, ModelState};
use pdnsm::coupling::{AdrMode, Analysis, Method, Model, ModelOptions, Scheme, Solver, StopAt};
use pdnsm::fe::master::{Control, LeadControl, LeadLoad, LoadKind, Master, NodalLoad};
use pdnsm::fe::mesh::Mesh;
use pdnsm::fe::q4::Elastic2d;
use pdnsm::fe::Observation;
use pdnsm::pd::{BondLaw, Failure, Host, Kernel, ParticleSet, PdBody, PdParams, Precrack, Role};
use proptest::prelude::*;

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1024)
}

/// Any f64, weighted towards the troublesome ones.
fn hostile_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -2.0f64..2.0,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(1e-300),
        1 => any::<f64>(),
    ]
}

fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![8 => -1.0f64..1.0, 1 => hostile_f64()]
}

fn quad() -> impl Strategy<Value = [[f64; 2]; 4]> {
    prop::array::uniform4(prop::array::uniform2(coord()))
}

/// A proper axis-aligned rectangle (ccw) inside [-0.5, 0.5]², at least 0.02 wide.
fn rect() -> impl Strategy<Value = [[f64; 2]; 4]> {
    (-0.5f64..0.3, -0.5f64..0.3, 0.02f64..0.2, 0.02f64..0.2)
        .prop_map(|(x, y, w, h)| [[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
}

fn precrack() -> impl Strategy<Value = Precrack> {
    (
        prop::array::uniform2(coord()),
        prop::array::uniform2(coord()),
        prop_oneof![Just(0.0), 0.0f64..0.05, hostile_f64()],
        any::<bool>(),
    )
        .prop_map(|(from, to, width, zero_length)| Precrack {
            from,
            to: if zero_length { from } else { to },
            width,
        })
}

fn material() -> Elastic2d {
    Elastic2d {
        youngs_modulus: 22e9,
        poissons_ratio: 1.0 / 3.0,
        thickness: 0.2,
        plane: pdnsm::fe::q4::Plane::Stress,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    /// Mesh::new on arbitrary small node/element lists: degenerate, inverted, non-convex,
    /// out-of-range, repeated nodes, non-finite coordinates.
    #[test]
    fn mesh_new_never_panics(
        nodes in prop::collection::vec(prop::array::uniform2(coord()), 0..12),
        elements in prop::collection::vec(prop::array::uniform4(0usize..14), 0..6),
    ) {
        if let Ok(mesh) = Mesh::new(nodes, elements) {
            // what a valid mesh promises: every element has positive area and can be located
            for e in 0..mesh.n_elements() {
                let c = mesh.centroid(e);
                prop_assert!(c[0].is_finite() && c[1].is_finite());
                let _ = mesh.locate(c, 1e-9);
            }
            let _ = mesh.boundary_edges();
            let _ = Master::new(mesh, material(), 2400.0);
        }
    }

    /// Mesh::grid on hostile grid lines (unsorted, repeated, NaN, huge).
    #[test]
    fn mesh_grid_never_panics(
        x in prop::collection::vec(hostile_f64(), 0..6),
        y in prop::collection::vec(hostile_f64(), 0..6),
    ) {
        let _ = Mesh::grid(&x, &y);
    }

    /// ParticleSet::build + PdBody::new on arbitrary quads, spacings, horizons and pre-cracks
    /// (zero length, outside, huge width, NaN).
    #[test]
    fn particle_grid_and_body_never_panic(
        region in prop::collection::vec(prop_oneof![4 => rect(), 1 => quad()], 0..3),
        host in prop::option::of(rect()),
        spacing in prop_oneof![4 => 0.005f64..0.05, 1 => hostile_f64()],
        ratio in prop_oneof![4 => 1.0f64..4.0, 1 => hostile_f64()],
        cracks in prop::collection::vec(precrack(), 0..3),
        kernel in prop_oneof![Just(Kernel::Constant), Just(Kernel::Conical), Just(Kernel::Huang)],
    ) {
        let horizon = spacing * ratio;
        let hosts: Vec<Host> = host
            .into_iter()
            .map(|quad| Host { quad, role: Role::Embedded, id: 0 })
            .collect();
        let origin = [-0.5, -0.5];
        // The path of the coupled model: parameters are validated first (horizon/spacing <= 20).
        // KNOWN BUG (pd/particles.rs, see `particle_grid_overflow_known_bug`): ParticleSet::build
        // itself overflows i64 on a horizon/spacing ratio or |coordinate|/spacing beyond ~9e18,
        // so such inputs are kept out of this property until it is fixed there.
        let params = PdParams { spacing, horizon, kernel, ..PdParams::paper() };
        let far = region.iter().chain(hosts.iter().map(|h| &h.quad)).flatten().flatten().any(|c| c.abs() > 1e6);
        if params.validate().is_err() || far {
            return Ok(());
        }
        if let Ok(set) = ParticleSet::build(spacing, horizon, origin, &region, &hosts, &cracks) {
            prop_assert_eq!(set.x.len(), set.key.len());
            prop_assert!(set.x.iter().all(|p| p[0].is_finite() && p[1].is_finite()));
            if let Ok(mut body) = PdBody::new(set, &params, &cracks) {
                if body.n_bonds() == 0 {
                    return Ok(()); // KNOWN BUG: see body_without_bonds_known_bug
                }
                let stats = body.iterate(2);
                prop_assert!(stats.residual.is_finite());
                prop_assert!(body.damage().iter().all(|d| (0.0..=1.0).contains(d)));
            }
        }
    }

    /// Huge particle counts are refused quickly (before allocating): tiny spacings.
    #[test]
    fn huge_particle_counts_are_refused(exp in 5.0f64..12.0, big in 1.0f64..1e6) {
        let spacing = 10f64.powf(-exp);
        let region = [[[0.0, 0.0], [big, 0.0], [big, big], [0.0, big]]];
        let r = ParticleSet::build(spacing, 3.0 * spacing, [0.0, 0.0], &region, &[], &[]);
        prop_assert!(r.is_err());
        let est = pd_memory_estimate(&region, spacing, 3.0 * spacing);
        prop_assert!(est > 1 << 30, "estimate {} for {} m at {} m", est, big, spacing);
    }

    /// Model::new on a small valid master with hostile options, substructures and pre-cracks;
    /// accepted models advance a few steps and restore their own state bit for bit.
    #[test]
    fn model_new_never_panics(
        spacing in prop_oneof![4 => 0.01f64..0.03, 1 => hostile_f64()],
        ratio in prop_oneof![4 => 1.0f64..3.5, 1 => hostile_f64()],
        s0 in prop_oneof![4 => 1e-5f64..1e-3, 1 => hostile_f64()],
        subs in prop::collection::vec(prop::collection::vec(0usize..10, 0..4), 0..3),
        cracks in prop::collection::vec(precrack(), 0..2),
        method in prop_oneof![Just(Method::Nsm), Just(Method::PdFem), Just(Method::FullPd), Just(Method::Fe)],
        time_step in prop::option::of(hostile_f64()),
        damping in prop::option::of(hostile_f64()),
        crack_damage in prop_oneof![Just(0.35), hostile_f64()],
        collapse_factor in prop_oneof![Just(10.0), hostile_f64()],
        adr in prop_oneof![
            (0usize..4).prop_map(AdrMode::Fixed),
            (hostile_f64(), 0usize..20).prop_map(|(tol, m)| AdrMode::Tolerance { tol, max_iterations: m }),
        ],
        load in prop_oneof![hostile_f64().prop_map(|i| LoadKind::Ramp { increment: i }), hostile_f64().prop_map(LoadKind::Constant)],
        solver in prop_oneof![Just(Solver::Equilibrium), Just(Solver::Adr)],
        scheme in prop_oneof![3 => Just(Scheme::Explicit), 1 => Just(Scheme::Quasistatic)],
        level_steps in prop_oneof![Just(1u64), Just(2u64), 0u64..4],
        break_fraction in prop_oneof![Just(0.05), hostile_f64()],
        control in prop_oneof![
            Just(LeadControl::Force),
            Just(LeadControl::Displacement),
            Just(LeadControl::Observation(Observation::Deflection { at: [0.2, 0.05], direction: [0.0, -1.0] })),
        ],
        stop_fraction in prop_oneof![Just(0.1), hostile_f64()],
    ) {
        let mesh = Mesh::grid(&[0.0, 0.05, 0.1, 0.15, 0.2], &[0.0, 0.05, 0.1]).unwrap();
        let mut master = Master::new(mesh, material(), 2400.0).unwrap();
        for j in 0..3 {
            master.fix(5 * j, 0);
            master.fix(5 * j, 1);
        }
        if master.add_lead_load(LeadLoad { nodes: vec![9], direction: [0.0, -1.0], kind: load, control, plate: false }).is_err() {
            return Ok(());
        }
        let pd = PdParams {
            spacing,
            horizon: spacing * ratio,
            bond_law: BondLaw::Brittle(Failure::CriticalStretch(s0)),
            ..PdParams::paper()
        };
        // fe in the quasi-static scheme cannot be built (Analysis::new's refusal)
        let Ok(analysis) = Analysis::new(method, scheme, solver) else {
            return Ok(());
        };
        let options = ModelOptions {
            analysis,
            pd: Some(pd),
            break_fraction,
            level_steps,
            level_tolerance: None,
            adr,
            precracks: cracks,
            time_step,
            damping,
            crack_damage,
            collapse_factor,
            stop_fraction,
            threads: 1,
            linear_substructures: false,
            pause_at_collar: false,
        };
        if let Ok(mut model) = Model::new(master, options, subs) {
            let s = model.state();
            match model.advance(3, StopAt::MaxSteps) {
                Ok(n) => prop_assert_eq!(n, 3),
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
            if model.restore(&s).is_ok() {
                prop_assert_eq!(model.state(), s);
            }
        }
    }
}

/// A model of the small master with column 0 as a substructure.
fn small_model() -> Model {
    let mesh = Mesh::grid(&[0.0, 0.05, 0.1, 0.15, 0.2], &[0.0, 0.05, 0.1]).unwrap();
    let mut master = Master::new(mesh, material(), 2400.0).unwrap();
    for j in 0..3 {
        master.fix(5 * j, 0);
        master.fix(5 * j, 1);
    }
    master
        .add_load(NodalLoad {
            nodes: vec![9],
            direction: [0.0, -1.0],
            kind: LoadKind::Ramp { increment: 400.0 },
            control: Control::Force,
            plate: false,
        })
        .unwrap();
    let pd = PdParams {
        spacing: 0.005,
        horizon: 0.015,
        ..PdParams::paper()
    };
    let options = ModelOptions {
        analysis: Analysis::explicit(Method::Nsm, Analysis::default_solver()),
        pd: Some(pd),
        threads: 1,
        ..ModelOptions::default()
    };
    Model::new(master, options, vec![vec![0, 4]]).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases() / 8 + 4, ..ProptestConfig::default() })]

    /// Restart at any step: advancing k steps, restoring into a fresh model and advancing the
    /// rest equals advancing all steps at once, bit for bit (also with bonds breaking).
    #[test]
    fn restart_at_any_step_is_bitwise(k in 0u64..120, rest in 1u64..60) {
        let mut one = small_model();
        one.advance(k + rest, StopAt::MaxSteps).unwrap();
        let mut first = small_model();
        first.advance(k, StopAt::MaxSteps).unwrap();
        let s = first.state();
        let mut second = small_model();
        second.restore(&s).unwrap();
        second.advance(rest, StopAt::MaxSteps).unwrap();
        prop_assert_eq!(one.state(), second.state());
    }

    /// Tampered states are refused with an error, never a panic, and never accepted silently
    /// when they cannot belong to the model.
    #[test]
    fn tampered_states_are_refused(
        cut in 0usize..4,
        which in 0usize..10,
        v in hostile_f64(),
        idx in any::<usize>(),
    ) {
        let mut m = small_model();
        m.advance(10, StopAt::MaxSteps).unwrap();
        let mut s: ModelState = m.state();
        match which {
            0 => { s.displacements.truncate(s.displacements.len().saturating_sub(cut + 1)); }
            1 => { let n = s.velocities.len(); s.velocities[idx % n] = f64::NAN; }
            2 => { s.time_step = v; if v > 0.0 && v.is_finite() { s.time_step = -1.0; } }
            3 => { s.substructures[0].elements.push(idx); }
            4 => { s.substructures[0].body.displacements.truncate(cut); }
            5 => { s.substructures[0].body.broken.push([idx, idx / 2]); }
            6 => { s.substructures[0].elements.clear(); }
            7 => { let e = s.substructures[0].elements[0]; s.substructures.push(s.substructures[0].clone()); s.substructures[1].elements = vec![e]; }
            8 => { s.time = if v > 0.0 && v.is_finite() { -v } else { v }; }
            _ => { s.step = 0; } // ten steps of time at step 0
        }
        let mut fresh = small_model();
        prop_assert!(fresh.restore(&s).is_err());
    }
}

#[test]
fn small_model_breaks_bonds_so_the_restart_property_covers_breakage() {
    let mut m = small_model();
    m.advance(180, StopAt::MaxSteps).unwrap();
    assert!(m.broken_bonds() > 0, "raise the load of small_model()");
}

#[test]
fn memory_estimate_refusal_names_the_estimate() {
    let mesh = Mesh::grid(&[0.0, 1.0, 2.0], &[0.0, 1.0]).unwrap();
    let mut master = Master::new(mesh, material(), 2400.0).unwrap();
    master.fix(0, 0);
    master.fix(0, 1);
    master.fix(3, 0);
    master.fix(3, 1);
    let pd = PdParams {
        spacing: 2e-4,
        horizon: 6e-4,
        ..PdParams::paper()
    };
    let options = ModelOptions {
        analysis: Analysis::explicit(Method::FullPd, Solver::Adr),
        pd: Some(pd),
        threads: 1,
        ..ModelOptions::default()
    };
    let t = std::time::Instant::now();
    let err = Model::new(master, options, vec![]).err().expect("refused");
    let msg = err.to_string();
    assert!(
        msg.contains("memory estimate") && msg.contains("GB"),
        "{msg}"
    );
    assert!(msg.contains("PDNSM_MEMORY_LIMIT"), "{msg}");
    // refused before allocating: no 100-million-particle grid was built
    assert!(t.elapsed().as_secs_f64() < 5.0);
}

#[test]
fn regressions() {
    // Inputs the properties above met (pinned so they stay fixed).
    // A pre-crack of zero length and zero width (a point): refused or harmless, never a panic.
    let region = [[[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]]];
    let c = Precrack {
        from: [0.05, 0.05],
        to: [0.05, 0.05],
        width: 0.0,
    };
    let _ = ParticleSet::build(0.01, 0.03, [0.0, 0.0], &region, &[], &[c]);
    // The memory estimate saturates instead of overflowing.
    let far = [[
        [1e300, 0.0],
        [1e300 + 1.0, 0.0],
        [1e300 + 1.0, 1.0],
        [1e300, 1.0],
    ]];
    assert_eq!(pd_memory_estimate(&far, 1e-300, 3e-300), u64::MAX);
    // Through the coupled model a far-away mesh is refused (degenerate at that scale, or over
    // the memory estimate), never handed to the particle grid.
    let mesh = Mesh::new(
        vec![
            [1e15, 0.0],
            [1e15 + 1.0, 0.0],
            [1e15 + 1.0, 1.0],
            [1e15, 1.0],
        ],
        vec![[0, 1, 2, 3]],
    );
    if let Ok(mesh) = mesh {
        let mut master = Master::new(mesh, material(), 2400.0).unwrap();
        master.fix(0, 0);
        master.fix(0, 1);
        master.fix(3, 0);
        let options = ModelOptions {
            analysis: Analysis::explicit(Method::FullPd, Solver::Adr),
            pd: Some(PdParams::paper()),
            threads: 1,
            ..ModelOptions::default()
        };
        let _ = Model::new(master, options, vec![]);
    }
}

/// Found by the Python fuzzer: horizon = spacing with the Huang kernel leaves a body without
/// bonds (c(δ) = 0), whose ADR step panicked; the coupled model refuses it now.
#[test]
fn body_without_bonds_is_refused_by_the_model() {
    let mesh = Mesh::grid(&[0.0, 0.05, 0.1, 0.15, 0.2], &[0.0, 0.05, 0.1]).unwrap();
    let mut master = Master::new(mesh, material(), 2400.0).unwrap();
    for j in 0..3 {
        master.fix(5 * j, 0);
        master.fix(5 * j, 1);
    }
    let pd = PdParams {
        spacing: 0.01,
        horizon: 0.01,
        kernel: Kernel::Huang,
        ..PdParams::paper()
    };
    for method in [Method::Nsm, Method::PdFem, Method::FullPd] {
        let options = ModelOptions {
            analysis: Analysis::explicit(method, Analysis::default_solver()),
            pd: Some(pd.clone()),
            threads: 1,
            ..ModelOptions::default()
        };
        let err = Model::new(master.clone(), options, vec![vec![0]]).err();
        let msg = err.map(|e| e.to_string()).unwrap_or_default();
        assert!(msg.contains("no bond"), "{method:?}: {msg}");
    }
}

/// Was a known bug: a `PdBody` without bonds panicked in `iterate`
/// (`chunks_mut(0)`); `PdParams::validate` now refuses a horizon where no bond carries force.
#[test]
fn body_without_bonds_known_bug() {
    let region = [[[0.0, 0.0], [0.05, 0.0], [0.05, 0.1], [0.0, 0.1]]];
    let set = ParticleSet::build(0.01, 0.01, [0.0, 0.0], &region, &[], &[]).unwrap();
    let p = PdParams {
        spacing: 0.01,
        horizon: 0.01,
        kernel: Kernel::Huang,
        ..PdParams::paper()
    };
    let r = std::panic::catch_unwind(move || PdBody::new(set, &p, &[]).map(|mut b| b.iterate(1)));
    assert!(
        matches!(r, Ok(Err(_))),
        "a body without bonds must be refused, not panic"
    );
}

/// Was a known bug: `ParticleSet::build` computed its cell range with
/// `as i64` casts and unchecked `+ pad`, which overflow (a panic in debug builds, wrap-around in
/// release) when horizon/spacing or |coordinate|/spacing is huge. The coupled model never gets
/// there (PdParams::validate caps the ratio at 20; the memory estimate refuses far regions), but
/// the builder now refuses such input itself (MAX_HORIZON_CELLS, MAX_GRID_INDEX).
#[test]
fn particle_grid_overflow_known_bug() {
    let region = [[[0.0, 0.0], [0.02, 0.0], [0.02, 0.02], [0.0, 0.02]]];
    let r = std::panic::catch_unwind(|| {
        ParticleSet::build(0.005, 0.005 * 1e300, [-0.5, -0.5], &region, &[], &[])
    });
    assert!(
        matches!(r, Ok(Err(_))),
        "ratio 1e300 must be refused, not overflow"
    );
    let far = [[
        [1e300, 0.0],
        [1e300 + 1e290, 0.0],
        [1e300 + 1e290, 1e290],
        [1e300, 1e290],
    ]];
    let r = std::panic::catch_unwind(|| ParticleSet::build(0.01, 0.03, [0.0, 0.0], &far, &[], &[]));
    assert!(
        matches!(r, Ok(Err(_))),
        "a region at 1e300 m must be refused, not overflow"
    );
}
