//! Criterion benchmarks of the PD hot path (issue 3 item 7): the bond pass on square grids
//! (DESIGN.md §4.1: δ = 3dx, constant kernel, all bonds intact) and one full ADR iteration on the
//! paper's substructure size (56 × 100 particles). Run with RAYON_NUM_THREADS=1 and 2.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use pdnsm::pd::{Failure, Kernel, ParticleSet, PdBody, PdParams, Role, SurfaceCorrection};

fn bench_params() -> PdParams {
    PdParams {
        spacing: 1e-3,
        horizon: 3e-3,
        kernel: Kernel::Constant,
        failure: Failure::CriticalStretch(1e100),
        surface_correction: SurfaceCorrection::None,
        ..PdParams::paper()
    }
}

fn bond_pass(c: &mut Criterion) {
    let mut g = c.benchmark_group("bond_pass");
    for n in [100usize, 300, 1000] {
        let mut body = PdBody::new(
            ParticleSet::grid_block(n, n, 1e-3, [0.0; 2]),
            &bench_params(),
            &[],
        )
        .unwrap();
        body.initialize_free(&|x| [1e-6 * (x[0] * 37.0).sin(), 1e-6 * (x[1] * 23.0).cos()]);
        g.throughput(Throughput::Elements(body.n_bonds() as u64));
        if n == 1000 {
            g.sample_size(10);
        }
        g.bench_with_input(
            BenchmarkId::from_parameter(format!("{n}x{n}")),
            &n,
            |b, _| b.iter(|| body.compute_forces()),
        );
    }
    g.finish();
}

fn adr_iteration(c: &mut Criterion) {
    // The paper's substructure: 50 × 100 free particles plus 3 embedded columns on each side.
    let mut set = ParticleSet::grid_block(56, 100, 0.002, [-0.006, 0.0]);
    for k in 0..set.x.len() {
        if set.key[k][0] < 3 || set.key[k][0] >= 53 {
            set.role[k] = Role::Embedded;
        }
    }
    let mut body = PdBody::new(set, &PdParams::paper(), &[]).unwrap();
    for p in 0..body.n_particles() {
        if body.roles()[p] == Role::Embedded {
            let x = body.positions()[p];
            body.set_prescribed(p, [1e-6 * x[0], 0.0]);
        }
    }
    let mut g = c.benchmark_group("adr_iteration");
    g.throughput(Throughput::Elements(body.n_bonds() as u64));
    g.bench_function("56x100_paper", |b| b.iter(|| body.iterate(1)));
    g.finish();
}

criterion_group!(benches, bond_pass, adr_iteration);
criterion_main!(benches);
