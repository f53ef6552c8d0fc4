//! What the coupled model's integration tests share: the paper's case I (docs/physics.md §8.1)
//! as a master, its substructures and the options of either solver.

#![allow(dead_code)] // each test crate uses a part

use pdnsm::coupling::{AdrMode, Analysis, Method, ModelOptions, Solver};
use pdnsm::fe::master::{Control, LeadControl, LeadLoad, LoadKind, Master};
use pdnsm::fe::mesh::Mesh;
use pdnsm::fe::q4::Elastic2d;
use pdnsm::pd::{BondLaw, Failure, PdParams};

pub fn case1_master(load: LoadKind) -> Master {
    case1_master_with(load, Control::Force)
}

/// Case I's master with its tip load, the lead, under force or displacement control or
/// controlled by an observation.
pub fn case1_master_with(load: LoadKind, control: impl Into<LeadControl>) -> Master {
    let mut m = case1_clamped();
    let nx = 20;
    let tip = 2 * nx + nx - 1; // (1.0, 0.1)
    assert!((m.mesh().nodes()[tip][0] - 1.0).abs() < 1e-12);
    assert!((m.mesh().nodes()[tip][1] - 0.1).abs() < 1e-12);
    m.add_lead_load(LeadLoad {
        nodes: vec![tip],
        direction: [0.0, -1.0],
        kind: load,
        control: control.into(),
        plate: false,
    })
    .unwrap();
    m
}

/// Case I's mesh, material and clamp, without a load.
pub fn case1_clamped() -> Master {
    let mut x = vec![0.0, 0.1];
    for k in 3..=20 {
        x.push(0.05 * k as f64);
    }
    let y = [0.0, 0.05, 0.1, 0.15, 0.2];
    let mesh = Mesh::grid(&x, &y).unwrap();
    let mat = Elastic2d {
        youngs_modulus: 22e9,
        poissons_ratio: 1.0 / 3.0,
        thickness: 0.2,
        plane: pdnsm::fe::q4::Plane::Stress,
    };
    let mut m = Master::new(mesh, mat, 2400.0).unwrap();
    let nx = x.len();
    assert_eq!(nx, 20);
    for j in 0..y.len() {
        m.fix(j * nx, 0);
        m.fix(j * nx, 1);
    }
    m
}

pub fn in_box(b: [f64; 4]) -> Vec<usize> {
    case1_master(LoadKind::Constant(0.0))
        .mesh()
        .elements_in_box(b, 1e-9)
}

/// The first column, x in [0, 0.1] (the paper's case I substructure).
pub fn column1() -> Vec<usize> {
    let e = in_box([0.0, 0.0, 0.1, 0.2]);
    assert_eq!(e.len(), 4);
    e
}

/// A 2 x 2 block around mid-span, away from column 1.
pub fn middle_block() -> Vec<usize> {
    let e = in_box([0.5, 0.05, 0.6, 0.15]);
    assert_eq!(e.len(), 4);
    e
}

/// The paper's scheme (one ADR iteration per master step): the tests written for the dynamic
/// collar.
pub fn options(method: Method, elastic: bool) -> ModelOptions {
    ModelOptions {
        analysis: Analysis::explicit(method, Solver::Adr),
        ..options_with(method, elastic)
    }
}

/// The default solver (substructures at equilibrium every step, docs/physics.md §5.7).
pub fn options_with(method: Method, elastic: bool) -> ModelOptions {
    let mut pd = PdParams::paper();
    if elastic {
        pd.bond_law = BondLaw::Brittle(Failure::CriticalStretch(1.0));
    }
    ModelOptions {
        analysis: Analysis::explicit(method, Analysis::default_solver()),
        pd: Some(pd),
        adr: AdrMode::Fixed(1),
        ..ModelOptions::default()
    }
}

/// [`options_with`] in the quasi-static scheme (docs/physics.md §5.8).
pub fn qs_options(method: Method, elastic: bool) -> ModelOptions {
    ModelOptions {
        analysis: Analysis::quasistatic(method).expect("a PD method"),
        ..options_with(method, elastic)
    }
}
