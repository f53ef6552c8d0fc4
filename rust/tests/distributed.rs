//! Substructures distributed over ranks (rust/src/coupling/model/distributed.rs, issue 15) give
//! bitwise the one-process model: ranks are threads here, joined by an in-process all-gather (the
//! MPI transport is the same trait, tested under `mpirun` by tests/test_mpi.py). The run creates
//! a substructure at run time whose cost moves the others to other ranks, so that a rank comes to
//! own an equilibrium substructure whose factor was stale and must rebuild it.

use std::sync::{Arc, Barrier, Mutex};

use pdnsm::coupling::model::ModelState;
use pdnsm::coupling::{AdrMode, Analysis, Collective, Method, Model, ModelOptions, Solver, StopAt};
use pdnsm::fe::master::{Control, LoadKind, Master, NodalLoad};
use pdnsm::fe::mesh::Mesh;
use pdnsm::fe::q4::Elastic2d;
use pdnsm::pd::PdParams;

/// Ranks as threads: every rank's buffer, in rank order, after a barrier.
struct ThreadComm {
    rank: usize,
    size: usize,
    slots: Arc<Mutex<Vec<Vec<u8>>>>,
    barrier: Arc<Barrier>,
}

impl Collective for ThreadComm {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.size
    }
    fn all_gather(&self, mine: &[u8]) -> Vec<Vec<u8>> {
        self.slots.lock().unwrap()[self.rank] = mine.to_vec();
        self.barrier.wait();
        let out = self.slots.lock().unwrap().clone();
        self.barrier.wait();
        out
    }
}

/// Case I's cantilever with a fast ramp (3 N per step), a coarse PD grid (so that the test is
/// cheap) and a critical stretch low enough that bonds break within the run.
fn model(solver: Solver) -> Model {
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
    for j in 0..y.len() {
        m.fix(j * nx, 0);
        m.fix(j * nx, 1);
    }
    m.add_load(NodalLoad {
        nodes: vec![2 * nx + nx - 1],
        direction: [0.0, -1.0],
        kind: LoadKind::Ramp { increment: 3.0 },
        control: Control::Force,
        plate: false,
    })
    .unwrap();
    let mut pd = PdParams::paper();
    pd.spacing = 0.01;
    pd.horizon = 0.03;
    pd.bond_law = pdnsm::pd::BondLaw::Brittle(pdnsm::pd::Failure::CriticalStretch(2e-5));
    let options = ModelOptions {
        analysis: Analysis::explicit(Method::Nsm, solver),
        pd: Some(pd),
        adr: AdrMode::Fixed(1),
        threads: 1,
        ..ModelOptions::default()
    };
    let col1 = m.mesh().elements_in_box([0.0, 0.0, 0.1, 0.2], 1e-9);
    let mid = m.mesh().elements_in_box([0.5, 0.05, 0.6, 0.15], 1e-9);
    Model::new(m, options, vec![col1, mid]).unwrap()
}

/// The run: 300 steps, a large region isolated at x = 0.75..1 (it outweighs the others, so the
/// assignment changes; it takes the tip node, whose force its particles then share, docs/
/// physics.md §5.11: their displacement and work travel with the exchange), 300 more. Returns
/// the final state and the owners seen.
fn scenario(mut m: Model) -> (ModelState, Vec<Vec<usize>>) {
    let mut owners = Vec::new();
    m.advance(300, StopAt::MaxSteps).unwrap();
    owners.push(m.substructure_owners());
    let far = m
        .master()
        .mesh()
        .elements_in_box([0.75, 0.0, 1.0, 0.2], 1e-9);
    assert!(m.isolate(&far).unwrap() > 0);
    assert!(m
        .master()
        .forces_on_particles(m.master().loads()[0].nodes[0]));
    m.advance(300, StopAt::MaxSteps).unwrap();
    owners.push(m.substructure_owners());
    assert!(m.loaded_displacement() > 0.0);
    (m.state(), owners)
}

fn distributed(solver: Solver, ranks: usize) -> Vec<(ModelState, Vec<Vec<usize>>)> {
    let slots = Arc::new(Mutex::new(vec![Vec::new(); ranks]));
    let barrier = Arc::new(Barrier::new(ranks));
    let handles: Vec<_> = (0..ranks)
        .map(|rank| {
            let comm = ThreadComm {
                rank,
                size: ranks,
                slots: Arc::clone(&slots),
                barrier: Arc::clone(&barrier),
            };
            std::thread::spawn(move || {
                let mut m = model(solver);
                m.distribute(Arc::new(comm));
                scenario(m)
            })
        })
        .collect();
    handles.into_iter().map(|h| h.join().unwrap()).collect()
}

fn check(solver: Solver) {
    let (want, _) = scenario(model(solver));
    if solver == Solver::Equilibrium {
        // (one ADR iteration per step lags this fast ramp: no bond breaks in its 600 steps)
        assert!(want.broken_total > 0, "bonds must break in the run");
    }
    assert_eq!(want.substructures.len(), 3);
    for ranks in [2, 3] {
        let got = distributed(solver, ranks);
        for (rank, (state, owners)) in got.iter().enumerate() {
            // bitwise: f64 compared by bits through PartialEq on the whole state
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&state.displacements),
                bits(&want.displacements),
                "{ranks} ranks, rank {rank}: D"
            );
            assert_eq!(state, &want, "{ranks} ranks, rank {rank}: the whole state");
            assert!(
                owners[0].iter().any(|&r| r != 0),
                "the substructures are spread"
            );
            assert_ne!(
                owners[0],
                owners[1][..2].to_vec(),
                "the isolation moves a substructure"
            );
        }
    }
}

#[test]
fn distributed_equilibrium_substructures_are_bitwise_the_one_process_ones() {
    check(Solver::Equilibrium);
}

#[test]
fn distributed_adr_substructures_are_bitwise_the_one_process_ones() {
    check(Solver::Adr);
}
