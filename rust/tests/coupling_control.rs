//! The coupled model at equilibrium and under control, on the paper's 76-element cantilever
//! (docs/physics.md §8.1): the quasi-static scheme against the independent equilibrium path
//! (§5.8), displacement control (§5.9), control by an observation in both schemes (§5.10) and
//! rigid plates (§5.11).

mod common;

use common::*;
use pdnsm::coupling::{Analysis, Method, Model, ModelOptions};
use pdnsm::fe::master::{Control, LeadControl, LoadKind, Master, NodalLoad};
use pdnsm::Error;

#[test]
#[ignore = "full tier (52,000 steps): .ci/run runs it with --ignored"]
fn quasistatic_case1_follows_the_independent_equilibrium_path() {
    // docs/physics.md §5.7: at equilibrium (an independent script), the first bond breaks at
    // 1394.03 N at the clamped top corner, the crack forms at 1.538 kN and runs through at that
    // load (1.545 kN on 15 N levels).
    let mut m = Model::new(
        case1_master(LoadKind::Ramp { increment: 0.03 }),
        ModelOptions {
            level_steps: 500,
            ..qs_options(Method::Nsm, false)
        },
        vec![column1()],
    )
    .unwrap();
    m.advance(52_000, pdnsm::coupling::StopAt::ThroughCrack)
        .unwrap();
    let ev = m.events().clone();
    eprintln!("{ev:?}, broken {}", m.broken_bonds());
    let first = ev.first_failure.expect("a first failure").load;
    // The first level at or above 1394.03 N: 1394.97 N.
    assert!(
        (1394.03..1394.03 + 15.0).contains(&first),
        "first failure {first}"
    );
    let el = ev.elastic_limit.expect("an elastic limit").load;
    assert!((el - 1544.97).abs() < 1e-6, "elastic limit {el}");
    let tc = ev.through_crack.expect("a through-crack").load;
    assert!((tc - 1544.97).abs() < 1e-6, "through-crack {tc}");
    let (lin, _) = m.substructure_residuals().unwrap().unwrap();
    assert!(lin < 1e-8, "residual {lin:e}");
}

/// Displacement control (docs/physics.md §5.9), static solves: the reaction under a prescribed
/// tip displacement equals the force that gives that displacement under force control, for NSM
/// and PD-FEM at equilibrium (the quasi-static scheme, elastic bonds).
#[test]
fn reaction_under_prescribed_displacement_equals_the_force_that_gives_it() {
    for method in [Method::Nsm, Method::PdFem] {
        let opts = || ModelOptions {
            level_steps: 1,
            ..qs_options(method, true)
        };
        let mut forced = Model::new(
            case1_master(LoadKind::Constant(1000.0)),
            opts(),
            vec![column1(), middle_block()],
        )
        .unwrap();
        forced
            .advance(1, pdnsm::coupling::StopAt::MaxSteps)
            .unwrap();
        let u = forced.loaded_displacement();
        assert!(u > 1e-4, "{method:?}: tip displacement {u}");
        let mut driven = Model::new(
            case1_master_with(LoadKind::Constant(u), Control::Displacement),
            opts(),
            vec![column1(), middle_block()],
        )
        .unwrap();
        driven
            .advance(1, pdnsm::coupling::StopAt::MaxSteps)
            .unwrap();
        let r = driven.load();
        assert!(
            (r - 1000.0).abs() < 1e-6 * 1000.0,
            "{method:?}: reaction {r} for the displacement of 1000 N"
        );
        assert_eq!(driven.loaded_displacement(), u);
        assert_eq!(driven.prescribed_displacement(0), Some(u));
        // The bodies are written at the level's equilibrium, although no bond broke in it: a
        // point of the root region reads its particles, at rest no more, and in equilibrium.
        let root = driven.displacement_at([0.1, 0.2]).unwrap();
        let master_corner = {
            let m = driven.master();
            let n = m.mesh().nodes_in_box([0.1, 0.2, 0.1, 0.2], 1e-9)[0];
            [m.d()[2 * n], m.d()[2 * n + 1]]
        };
        assert!(
            (root[0] - master_corner[0]).abs() < 0.1 * master_corner[0].abs(),
            "{method:?}: particle {root:?} against the master's corner {master_corner:?}"
        );
        let (lin, _) = driven.substructure_residuals().unwrap().unwrap();
        assert!(lin < 1e-8, "{method:?}: residual {lin:e}");
    }
}

/// Case I under displacement control at equilibrium: the peak reaction is the force-controlled
/// through-crack load (1544.97 N on the same 500-step levels, the test above), and past it the
/// reaction drops: the run stops at the load drop.
#[test]
#[ignore = "full tier (80,000 steps): .ci/run runs it with --ignored"]
fn case1_displacement_control_peaks_at_the_through_crack_load() {
    // 1.10718573e-4 m per 1000 N: 51,500 steps reach 1545 N's displacement.
    let inc = 1.545 * 1.10718573e-4 / 51_500.0;
    let mut m = Model::new(
        case1_master_with(LoadKind::Ramp { increment: inc }, Control::Displacement),
        ModelOptions {
            level_steps: 100,
            ..qs_options(Method::Nsm, false)
        },
        vec![column1()],
    )
    .unwrap();
    m.advance(80_000, pdnsm::coupling::StopAt::LoadDrop)
        .unwrap();
    let ev = m.events().clone();
    eprintln!("{ev:?}");
    let peak = ev.peak.expect("a peak").load;
    assert!(
        (peak - 1544.97).abs() < 0.01 * 1544.97,
        "peak {peak} against the force-controlled 1544.97 N"
    );
    // The events found in a level carry the reaction before it: the load carried when the
    // crack formed, never above the peak.
    let el = ev.elastic_limit.expect("an elastic limit").load;
    assert!(
        el <= peak && el > 0.98 * peak,
        "elastic limit {el}, peak {peak}"
    );
    let drop = ev.load_drop.expect("the load drops after the peak");
    assert!(drop.step > ev.peak.unwrap().step);
    assert!(drop.load.abs() < 0.1 * peak);
}

/// Control by an observation (docs/physics.md §5.10), static solves: prescribing the value that
/// 1000 N gives to an observation (the tip deflection; a gauge across the root, in the PD
/// region) makes the controlled force 1000 N again.
#[test]
fn observation_control_finds_the_force_that_gives_the_observation() {
    use pdnsm::coupling::Observation;
    let opts = || ModelOptions {
        level_steps: 1,
        ..qs_options(Method::Nsm, true)
    };
    let gauges = [
        Observation::Deflection {
            at: [1.0, 0.2],
            direction: [0.0, -1.0],
        },
        Observation::Gauge {
            from: [0.0, 0.2],
            to: [0.02, 0.2],
        },
    ];
    for obs in gauges {
        let mut forced = Model::new(
            case1_master(LoadKind::Constant(1000.0)),
            opts(),
            vec![column1()],
        )
        .unwrap();
        forced
            .advance(1, pdnsm::coupling::StopAt::MaxSteps)
            .unwrap();
        let target = forced.observe(&obs).unwrap();
        assert!(target > 0.0, "{obs:?}: {target}");
        let mut driven = Model::new(
            case1_master_with(LoadKind::Constant(target), LeadControl::Observation(obs)),
            opts(),
            vec![column1()],
        )
        .unwrap();
        driven
            .advance(1, pdnsm::coupling::StopAt::MaxSteps)
            .unwrap();
        let f = driven.load();
        assert!((f - 1000.0).abs() < 1e-6 * 1000.0, "{obs:?}: force {f}");
        let o = driven.observe(&obs).unwrap();
        assert!(
            (o - target).abs() <= 1e-9 * target,
            "{obs:?}: {o} against {target}"
        );
    }
    // The explicit scheme's feedback needs damping, naming the keys.
    let refused = Model::new(
        case1_master_with(
            LoadKind::Constant(1e-5),
            LeadControl::Observation(gauges[0]),
        ),
        ModelOptions {
            damping: Some(0.0),
            ..options_with(Method::Nsm, true)
        },
        vec![column1()],
    );
    assert!(
        matches!(refused, Err(Error::Unsupported(m)) if m.contains("load.control") && m.contains("analysis.damping"))
    );
}

/// The tip deflection of case I's master per 1000 N at its mid-height tip node, from OpenSees
/// (docs/validation.md §1).
const OPENSEES_TIP_PER_KN: f64 = 1.10718573e-4;

/// Case I's master under control of its tip deflection (the load node, along the load), the
/// target constant (`Constant`) or a ramp; explicit fe.
fn tip_controlled(kind: LoadKind) -> Model {
    use pdnsm::coupling::Observation;
    Model::new(
        case1_master_with(
            kind,
            LeadControl::Observation(Observation::Deflection {
                at: [1.0, 0.1],
                direction: [0.0, -1.0],
            }),
        ),
        ModelOptions {
            analysis: Analysis::Fe,
            ..ModelOptions::default()
        },
        vec![],
    )
    .unwrap()
}

/// Steps of `model` covering `periods` of the slowest closed-loop pole of the feedback at the
/// default damping α = 2ω1, σ = 0.191 ω1 (docs/physics.md §5.10), i.e. 1.53 k_i.
fn settling_steps(model: &Model, periods: f64) -> u64 {
    let sigma = 0.191 / 0.125 * model.feedback_rate();
    (periods / (sigma * model.time_step())).ceil() as u64
}

#[test]
fn explicit_tip_control_settles_to_the_static_force_of_the_deflection() {
    // A constant target: the integral feedback settles where the observation equals it, at the
    // static force of that deflection, 1000 N for the OpenSees deflection (the master equals
    // OpenSees to 1e-8). After 12 time constants of the slowest pole (e^-12 = 6e-6 of the start)
    // the force is within 1e-4 of it.
    let mut m = tip_controlled(LoadKind::Constant(OPENSEES_TIP_PER_KN));
    let c = m.feedback_compliance();
    assert!(
        (c * 1000.0 / OPENSEES_TIP_PER_KN - 1.0).abs() < 1e-6,
        "static compliance {c:e} m/N"
    );
    let n = settling_steps(&m, 12.0);
    m.advance(n, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let f = m.load();
    assert!(
        (f - 1000.0).abs() < 1e-4 * 1000.0,
        "force {f} N after {n} steps"
    );
    // the energy guard saw the controlled force's work: the work equals the strain energy of
    // the settled state (½ f·u, all of the kinetic energy damped out) within the damping's loss
    let w = m.external_work();
    let u = m.master().strain_energy();
    assert!(
        w >= u && u > 0.45 * f * OPENSEES_TIP_PER_KN,
        "work {w} J, strain energy {u} J"
    );
}

#[test]
fn explicit_tip_control_tracks_a_ramp_with_the_integral_lag() {
    // On a ramp of r per step the error of an integral law settles to r / (k_i Δt) (the force
    // must grow by r / c per step, and it grows by k_i Δt e / c): docs/physics.md §5.10.
    let r = 2e-9;
    let mut m = tip_controlled(LoadKind::Ramp { increment: r });
    let n = settling_steps(&m, 10.0);
    m.advance(n, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    use pdnsm::coupling::Observation;
    let obs = Observation::Deflection {
        at: [1.0, 0.1],
        direction: [0.0, -1.0],
    };
    let lag = r * n as f64 - m.observe(&obs).unwrap();
    let bound = r / (m.feedback_rate() * m.time_step());
    assert!(
        (lag / bound - 1.0).abs() < 1e-3,
        "lag {lag:e} m, bound {bound:e} m"
    );
}

/// The gauge on the top face at the root, inside case I's PD column (the nearest free particles).
const ROOT_GAUGE: pdnsm::coupling::Observation = pdnsm::coupling::Observation::Gauge {
    from: [0.0, 0.2],
    to: [0.02, 0.2],
};

/// The root gauge that 1000 N gives in a force-controlled static level of the quasi-static
/// scheme (an independent solve), with `method`'s PD column under the equilibrium solver.
fn root_gauge_at_1000_n(method: Method) -> f64 {
    let mut forced = Model::new(
        case1_master(LoadKind::Constant(1000.0)),
        ModelOptions {
            level_steps: 1,
            ..qs_options(method, true)
        },
        vec![column1()],
    )
    .unwrap();
    forced
        .advance(1, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    forced.observe(&ROOT_GAUGE).unwrap()
}

/// Case I explicit, its tip load controlled by the root gauge at the constant `target`.
fn root_gauge_controlled(method: Method, target: f64) -> Model {
    Model::new(
        case1_master_with(
            LoadKind::Constant(target),
            LeadControl::Observation(ROOT_GAUGE),
        ),
        options_with(method, true),
        vec![column1()],
    )
    .unwrap()
}

#[test]
fn explicit_gauge_control_in_a_pd_region_settles_and_restarts_bitwise() {
    // NSM, the equilibrium solver: the feedback holds the gauge at what 1000 N gives statically.
    let target = root_gauge_at_1000_n(Method::Nsm);
    let mut m = root_gauge_controlled(Method::Nsm, target);
    let n = settling_steps(&m, 12.0);
    let half = n / 2;
    m.advance(half, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let state = m.state();
    m.advance(n - half, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    let f = m.load();
    assert!(
        (f - 1000.0).abs() < 1e-4 * 1000.0,
        "force {f} N after {n} steps"
    );
    let o = m.observe(&ROOT_GAUGE).unwrap();
    assert!(
        (o / target - 1.0).abs() < 1e-4,
        "gauge {o:e} against {target:e}"
    );
    // restart: a fresh model restored at half-way continues bit for bit
    let mut r = root_gauge_controlled(Method::Nsm, target);
    r.restore(&state).unwrap();
    r.advance(n - half, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    assert_eq!(r.load().to_bits(), f.to_bits());
    assert_eq!(r.state(), m.state());
}

#[test]
fn explicit_gauge_control_with_pdfem_settles_to_the_static_force() {
    // PD-FEM's master has no elements in the PD column (its clamp is the PD body's): the gain's
    // first frequency is the whole master's, the compliance the quasi-static system's. Target:
    // the gauge that 1000 N gives in a static level; the feedback settles to 1000 N (1e-4).
    let target = root_gauge_at_1000_n(Method::PdFem);
    let mut m = root_gauge_controlled(Method::PdFem, target);
    let n = settling_steps(&m, 12.0);
    m.advance(n, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let f = m.load();
    assert!(
        (f - 1000.0).abs() < 1e-4 * 1000.0,
        "force {f} N after {n} steps"
    );
}

/// Case I with its 1000 N spread over the five nodes of the tip edge (x = 1), through a rigid
/// plate (`plate = true`, docs/physics.md §5.11) or not.
fn case1_tip_edge(kind: LoadKind, control: Control, plate: bool) -> Master {
    let mut m = case1_clamped();
    let edge: Vec<usize> = (0..m.mesh().n_nodes())
        .filter(|&n| (m.mesh().nodes()[n][0] - 1.0).abs() < 1e-12)
        .collect();
    assert_eq!(edge.len(), 5);
    m.add_load(NodalLoad {
        nodes: edge,
        direction: [0.0, -1.0],
        kind,
        control,
        plate,
    })
    .unwrap();
    m
}

#[test]
fn a_plate_over_master_nodes_moves_them_as_one_and_its_reaction_is_the_force() {
    // The static solve (quasi-static scheme, Pᵀ K P): the plate's nodes move alike to the bit;
    // prescribing that displacement on the same nodes gives back 1000 N as the reaction (1e-9);
    // the collapse compliance's CG (the same reduction, element by element) agrees (1e-9); the
    // explicit master with the plate as one DOF of the summed mass settles to it (1e-4); and
    // without the plate the nodes do not move alike (the plate is a constraint), the edge's mean
    // deflection larger (a constraint only stiffens).
    let qs_opts = ModelOptions {
        ..qs_options(Method::Nsm, true)
    };
    let edge_uy = |m: &Model| -> Vec<f64> {
        let l = &m.master().loads()[0];
        l.nodes.iter().map(|&n| m.master().d()[2 * n + 1]).collect()
    };
    let mut qs = Model::new(
        case1_tip_edge(LoadKind::Constant(1000.0), Control::Force, true),
        qs_opts.clone(),
        vec![],
    )
    .unwrap();
    qs.advance(1, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let u = edge_uy(&qs);
    assert!(u.iter().all(|&v| v == u[0]) && u[0] < 0.0, "{u:?}");
    let w = qs.loaded_displacement();
    assert_eq!(w, -u[0]);
    assert!((qs.compliance() * 1000.0 / w - 1.0).abs() < 1e-9);
    let mut dc = Model::new(
        case1_tip_edge(LoadKind::Constant(w), Control::Displacement, false),
        qs_opts.clone(),
        vec![],
    )
    .unwrap();
    dc.advance(1, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let r = dc.master().reactions()[0];
    assert!((r / 1000.0 - 1.0).abs() < 1e-9, "reaction {r}");
    let mut ex = Model::new(
        case1_tip_edge(LoadKind::Constant(1000.0), Control::Force, true),
        options(Method::Fe, true),
        vec![],
    )
    .unwrap();
    ex.advance(20000, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    let ue = edge_uy(&ex);
    assert!(ue.iter().all(|&v| v == ue[0]));
    assert!(
        (ex.loaded_displacement() / w - 1.0).abs() < 1e-4,
        "explicit {:e} vs static {w:e}",
        ex.loaded_displacement()
    );
    let mut free = Model::new(
        case1_tip_edge(LoadKind::Constant(1000.0), Control::Force, false),
        qs_opts,
        vec![],
    )
    .unwrap();
    free.advance(1, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let uf = edge_uy(&free);
    assert!(uf.iter().any(|&v| v != uf[0]));
    assert!(free.loaded_displacement() > w);
    eprintln!(
        "plate over the tip edge: {w:e} m (free edge mean {:e} m), reaction {r} N",
        free.loaded_displacement()
    );
}

#[test]
fn explicit_control_of_a_force_shared_by_pd_particles_settles_to_the_static_force() {
    // Case I with its tip column in PD: the tip force is shared by the particles within a
    // horizon of the tip node (docs/physics.md §5.11), and the tip deflection is read at the
    // nearest free particle. Target: the deflection that 1000 N gives in a static level (an
    // independent solve); the explicit feedback, its compliance from the unit response with the
    // region's load column, settles to 1000 N (1e-4).
    use pdnsm::coupling::Observation;
    let column = in_box([0.95, 0.0, 1.0, 0.2]);
    let obs = Observation::Deflection {
        at: [1.0, 0.1],
        direction: [0.0, -1.0],
    };
    let mut forced = Model::new(
        case1_master(LoadKind::Constant(1000.0)),
        ModelOptions {
            level_steps: 1,
            ..qs_options(Method::Nsm, true)
        },
        vec![column.clone()],
    )
    .unwrap();
    forced
        .advance(1, pdnsm::coupling::StopAt::MaxSteps)
        .unwrap();
    let target = forced.observe(&obs).unwrap();
    let mut m = Model::new(
        case1_master_with(LoadKind::Constant(target), LeadControl::Observation(obs)),
        options_with(Method::Nsm, true),
        vec![column],
    )
    .unwrap();
    assert!(m
        .master()
        .forces_on_particles(m.master().loads()[0].nodes[0]));
    let n = settling_steps(&m, 12.0);
    m.advance(n, pdnsm::coupling::StopAt::MaxSteps).unwrap();
    let f = m.load();
    eprintln!("shared controlled force after {n} steps: {f} N");
    assert!(
        (f - 1000.0).abs() < 1e-4 * 1000.0,
        "force {f} N after {n} steps"
    );
}
