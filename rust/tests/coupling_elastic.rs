//! The coupled model in the elastic range, on the paper's 76-element cantilever (docs/physics.md §8.1):
//! corrector cancellation, elastic transparency of NSM and PD-FEM against the master alone, and
//! the coupled critical time step (docs/physics.md §5.6).

mod common;

use common::*;
use pdnsm::coupling::{Method, Model, ModelOptions};
use pdnsm::fe::master::LoadKind;
use pdnsm::Error;

#[test]
fn corrector_cancels_exactly_with_linear_substructures() {
    let steps = 2000;
    let mut fe = Model::new(
        case1_master(LoadKind::Constant(1000.0)),
        options(Method::Fe, true),
        vec![],
    )
    .unwrap();
    let mut opt = options(Method::Nsm, true);
    opt.linear_substructures = true;
    // Two separate substructures: column 1 and a block in the middle.
    let mid = middle_block();
    let mut nsm = Model::new(
        case1_master(LoadKind::Constant(1000.0)),
        opt,
        vec![column1(), mid],
    )
    .unwrap();
    assert_eq!(nsm.substructures().len(), 2);
    // Same step for both so that the comparison is of the corrector only.
    let dt = fe.time_step().min(nsm.time_step());
    let mut fe_opt = options(Method::Fe, true);
    fe_opt.time_step = Some(dt);
    fe = Model::new(case1_master(LoadKind::Constant(1000.0)), fe_opt, vec![]).unwrap();
    let mut nsm_opt = options(Method::Nsm, true);
    nsm_opt.linear_substructures = true;
    nsm_opt.time_step = Some(dt);
    nsm = Model::new(
        case1_master(LoadKind::Constant(1000.0)),
        nsm_opt,
        vec![column1(), middle_block()],
    )
    .unwrap();
    fe.advance(steps, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    nsm.advance(steps, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    let a = fe.master().d();
    let b = nsm.master().d();
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(scale > 1e-6);
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(
        diff <= 1e-12 * scale,
        "max difference {diff:e} vs scale {scale:e}"
    );
}

#[test]
fn coupled_critical_step_is_the_collar_limited_one_and_a_larger_step_is_refused() {
    let nsm = Model::new(
        case1_master(LoadKind::Ramp { increment: 0.03 }),
        options(Method::Nsm, false),
        vec![column1()],
    )
    .unwrap();
    let fe_crit = nsm.critical_time_step_fe();
    let crit = nsm.critical_time_step();
    // docs/physics.md §4.5 / §5.6: 1.549e-5 s for the master alone, 8.73e-6 s with case I's collar.
    assert!(
        (fe_crit / 1.549e-5 - 1.0).abs() < 0.01,
        "fe critical {fe_crit:e}"
    );
    assert!(
        (crit / 8.73e-6 - 1.0).abs() < 0.05,
        "coupled critical {crit:e}"
    );
    assert!((nsm.time_step() / (0.9 * crit) - 1.0).abs() < 1e-12);
    let mut opt = options(Method::Nsm, false);
    opt.time_step = Some(1.1 * crit);
    match Model::new(
        case1_master(LoadKind::Ramp { increment: 0.03 }),
        opt,
        vec![column1()],
    ) {
        Err(Error::TimeStep {
            given, critical, ..
        }) => {
            assert!((given / (1.1 * crit) - 1.0).abs() < 1e-12);
            assert!((critical / crit - 1.0).abs() < 1e-9);
        }
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("a step 10% above the coupled critical one was accepted"),
    }
}

#[test]
fn equilibrium_substructures_keep_the_masters_critical_step() {
    // docs/physics.md §5.7: at equilibrium the region is a superelement S in place of K_s, and an
    // independent check found case I's coupled step equal to the master's own to 8 digits.
    for method in [Method::Nsm, Method::PdFem] {
        let m = Model::new(
            case1_master(LoadKind::Ramp { increment: 0.03 }),
            options_with(method, false),
            vec![column1()],
        )
        .unwrap();
        let (crit, fe) = (m.critical_time_step(), m.critical_time_step_fe());
        // NSM keeps the replaced elements' mass on the master: the step is the master's.
        // PD-FEM removes it (the superelement has none), so the step is somewhat shorter.
        let ok = match method {
            Method::Nsm => (crit / fe - 1.0).abs() < 1e-6,
            _ => crit > 0.9 * fe && crit <= fe * (1.0 + 1e-6),
        };
        assert!(ok, "{method:?}: coupled {crit:e} vs master {fe:e}");
        assert!(m.substructures()[0].region().is_some());
    }
}

#[test]
fn equilibrium_nsm_settles_to_the_adr_elastic_deflection_of_the_same_region() {
    // The same region and load: the equilibrium solver's settled tip equals ADR's settled one
    // (both are the static solution of the same linearised region, to O(strain)).
    let run = |opts: ModelOptions, steps: u64| {
        let mut m = Model::new(
            case1_master(LoadKind::Constant(1000.0)),
            opts,
            vec![column1()],
        )
        .unwrap();
        m.advance(steps, pdnsm::coupling::StopAt::MaxSteps).unwrap();
        m.loaded_displacement()
    };
    let eq = run(options_with(Method::Nsm, true), 20000);
    let adr = run(options(Method::Nsm, true), 40000);
    assert!(
        (eq / adr - 1.0).abs() < 2e-3,
        "equilibrium {eq:e} vs adr {adr:e}"
    );
}

fn settled_tip(method: Method, steps: u64) -> f64 {
    let subs = if method == Method::Fe {
        vec![]
    } else {
        vec![column1()]
    };
    let mut m = Model::new(
        case1_master(LoadKind::Constant(1000.0)),
        options(method, true),
        subs,
    )
    .unwrap();
    m.advance(steps, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let u1 = m.loaded_displacement();
    m.advance(2000, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let u2 = m.loaded_displacement();
    assert!(
        (u1 - u2).abs() < 2e-3 * u2.abs(),
        "{method:?} not settled: {u1:e} -> {u2:e}"
    );
    assert_eq!(m.broken_bonds(), 0);
    u2
}

#[test]
fn nsm_and_pdfem_are_elastically_transparent() {
    let fe = settled_tip(Method::Fe, 20000);
    // docs/physics.md §7: Q4 76-element mesh, load at mid-height node: 0.1107 mm per kN.
    assert!((fe / 1.107e-4 - 1.0).abs() < 0.01, "fe tip {fe:e}");
    let nsm = settled_tip(Method::Nsm, 30000);
    let pdfem = settled_tip(Method::PdFem, 30000);
    eprintln!(
        "elastic tip deflection per kN: fe {:.5} mm, nsm {:.5} mm ({:+.2}%), pdfem {:.5} mm ({:+.2}% vs nsm)",
        fe * 1e3,
        nsm * 1e3,
        100.0 * (nsm / fe - 1.0),
        pdfem * 1e3,
        100.0 * (pdfem / nsm - 1.0)
    );
    assert!((nsm / fe - 1.0).abs() < 0.04, "nsm {nsm:e} vs fe {fe:e}");
    assert!(
        (pdfem / nsm - 1.0).abs() < 0.01,
        "pdfem {pdfem:e} vs nsm {nsm:e}"
    );
}

#[test]
fn isolate_takes_the_elements_under_the_load_and_merges_touching_sets() {
    let mut m = Model::new(
        case1_master(LoadKind::Ramp { increment: 0.03 }),
        options(Method::Nsm, false),
        vec![],
    )
    .unwrap();
    let tip = m.master().loads()[0].nodes[0];
    let tip_elements = in_box([0.95, 0.05, 1.0, 0.15]);
    assert_eq!(tip_elements.len(), 2);
    assert!(!m.master().forces_on_particles(tip));
    // The tip node loses its last linear elements: its force moves to the particles near it
    // (docs/physics.md §5.11), and the master no longer pushes the node.
    assert_eq!(m.isolate(&tip_elements).unwrap(), 2);
    assert!(m.master().forces_on_particles(tip));
    let mut f = vec![0.0; m.master().n_dofs()];
    m.master().external_force(10, &mut f);
    assert!(f.iter().all(|&v| v == 0.0));
    assert_eq!(m.substructures().len(), 1);
    let root_top = in_box([0.0, 0.15, 0.1, 0.2]);
    assert_eq!(m.isolate(&root_top).unwrap(), 1);
    assert_eq!(m.substructures().len(), 2);
    // An element touching a substructure merges with it.
    let below = in_box([0.0, 0.1, 0.1, 0.15]);
    assert_eq!(m.isolate(&below).unwrap(), 1);
    assert_eq!(m.substructures().len(), 2);
    let root = m
        .substructures()
        .iter()
        .find(|s| s.elements().contains(&root_top[0]))
        .unwrap();
    assert_eq!(root.elements().len(), 2);
    // A distant element makes another, independent substructure.
    let far = in_box([0.5, 0.15, 0.55, 0.2]);
    assert_eq!(m.isolate(&far).unwrap(), 1);
    assert_eq!(m.substructures().len(), 3);
}

#[test]
fn a_tip_force_shared_by_pd_particles_is_elastically_transparent() {
    // Case I with its tip column (x in [0.95, 1]) in PD: the tip node has no linear element, so
    // the 1000 N are shared by the particles within a horizon of it (docs/physics.md §5.11),
    // a load column of the region carried to the master by −S_el λ. The static tip deflection
    // (their work-conjugate displacement) is the master's alone, 0.1107 mm per kN, within NSM's
    // elastic transparency bound (4 %, `nsm_and_pdfem_are_elastically_transparent`), and the
    // explicit scheme with the equilibrium solver settles to it. (ADR against the region at the
    // same D: the unit test in rust/src/coupling/substructure/loads.rs.)
    let column = in_box([0.95, 0.0, 1.0, 0.2]);
    assert_eq!(column.len(), 4);
    let build = |opts: ModelOptions| {
        let m = Model::new(
            case1_master(LoadKind::Constant(1000.0)),
            opts,
            vec![column.clone()],
        )
        .unwrap();
        assert!(m
            .master()
            .forces_on_particles(m.master().loads()[0].nodes[0]));
        m
    };
    let mut qs = build(ModelOptions {
        ..qs_options(Method::Nsm, true)
    });
    qs.advance(1, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let u_static = qs.loaded_displacement();
    let mut ex = build(options_with(Method::Nsm, true));
    ex.advance(20000, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    let u_ex = ex.loaded_displacement();
    eprintln!("shared tip force: static {u_static:e} m, explicit settled {u_ex:e} m");
    assert!(
        (u_static / 1.107e-4 - 1.0).abs() < 0.04,
        "static {u_static:e} vs the master's 1.107e-4"
    );
    assert!(
        (u_ex / u_static - 1.0).abs() < 1e-6,
        "explicit {u_ex:e} vs static {u_static:e}"
    );
}

#[test]
fn simulated_time_sums_the_steps_across_a_change_of_time_step() {
    let mut m = Model::new(
        case1_master(LoadKind::Ramp { increment: 0.03 }),
        options(Method::Nsm, false),
        vec![],
    )
    .unwrap();
    let dt_fe = m.time_step();
    for _ in 0..40 {
        m.step().unwrap();
    }
    assert_eq!(m.time(), (0..40).fold(0.0, |t, _| t + dt_fe));
    // Isolating an element stiffens the auxiliary nodes: the step shrinks (docs/physics.md §5.6).
    m.isolate(&in_box([0.0, 0.15, 0.1, 0.2])).unwrap();
    let dt_pd = m.time_step();
    assert!(dt_pd < 0.9 * dt_fe, "{dt_pd:e} vs {dt_fe:e}");
    for _ in 0..60 {
        m.step().unwrap();
    }
    let expected = (0..60).fold((0..40).fold(0.0, |t, _| t + dt_fe), |t, _| t + dt_pd);
    assert!((m.time() - expected).abs() <= 1e-15 * expected);
    // Not step × Δt, which would rescale the whole past to the new step.
    assert!((m.time() - 100.0 * dt_pd) > 30.0 * (dt_fe - dt_pd));
    // A checkpoint carries it.
    let s = m.state();
    assert_eq!(s.time, m.time());
}

#[test]
fn clamp_layer_continues_past_a_substructure_but_not_past_a_free_corner() {
    let top_left = in_box([0.0, 0.15, 0.1, 0.2]);
    let m = Model::new(
        case1_master(LoadKind::Ramp { increment: 0.03 }),
        options(Method::Nsm, false),
        vec![top_left],
    )
    .unwrap();
    let body = m.substructures()[0].body();
    let fixed: Vec<[f64; 2]> = (0..body.n_particles())
        .filter(|&i| body.roles()[i] == pdnsm::pd::Role::Fixed)
        .map(|i| body.positions()[i])
        .collect();
    assert!(fixed.iter().all(|p| p[0] < 0.0));
    // The clamp goes on below y = 0.15 (the next element's edge is clamped too) ...
    assert!(fixed.iter().any(|p| p[1] < 0.15));
    // ... but not above the beam's free top face.
    assert!(fixed.iter().all(|p| p[1] < 0.2));
}
