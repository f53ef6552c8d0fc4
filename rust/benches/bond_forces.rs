//! Benchmarks of the PD hot path (issue 3 item 7): the bond pass on square grids (docs/design.md
//! §4.1: δ = 3dx, constant kernel, all bonds intact) and one full ADR iteration on the paper's
//! substructure size (56 × 100 particles), each on a team of 1 and of 2 threads. A plain harness
//! (`harness = false`, std only: docs/decisions.md "Benchmarks without criterion"): every case
//! runs in samples of a fixed number of calls after a warm-up, and its min and median µs per call
//! are printed with the bonds per second of the median.
//!
//! `cargo bench --bench bond_forces` runs every case; `PDNSM_QUICK=1 cargo bench --bench
//! bond_forces` instead runs a quick interleaved A/B probe on a shared machine: 1- and 2-thread
//! pools side by side, batches alternated, min and median µs per call printed (the minimum is the
//! least disturbed by other processes).

use std::time::Instant;

use pdnsm::pd::{BondLaw, Failure, Kernel, ParticleSet, PdBody, PdParams, Role, SurfaceCorrection};

fn bench_params() -> PdParams {
    PdParams {
        spacing: 1e-3,
        horizon: 3e-3,
        kernel: Kernel::Constant,
        bond_law: BondLaw::Brittle(Failure::CriticalStretch(1e100)),
        surface_correction: SurfaceCorrection::None,
        ..PdParams::paper()
    }
}

/// A square grid of n × n particles with a small smooth displacement (every bond intact).
fn grid_body(n: usize) -> PdBody {
    let mut body = PdBody::new(
        ParticleSet::grid_block(n, n, 1e-3, [0.0; 2]),
        &bench_params(),
        &[],
    )
    .unwrap();
    body.initialize_free(&|x| [1e-6 * (x[0] * 37.0).sin(), 1e-6 * (x[1] * 23.0).cos()]);
    body
}

/// The paper's substructure: 50 × 100 free particles plus 3 embedded columns on each side.
fn paper_body() -> PdBody {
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
    body
}

/// (min, median) of `v` (sorted in place).
fn min_median(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

/// Time `call` on a team of `threads`: one warm-up sample, then `samples` samples of `calls`
/// calls each; prints the case's min and median µs per call and the bonds per second of the
/// median.
fn measure<R>(
    name: &str,
    threads: usize,
    bonds: usize,
    samples: usize,
    calls: usize,
    mut call: impl FnMut() -> R,
) {
    let team = pdnsm::par::Team::new(threads).unwrap();
    let mut us = Vec::with_capacity(samples);
    team.install(|| {
        for s in 0..=samples {
            let t = Instant::now();
            for _ in 0..calls {
                std::hint::black_box(call());
            }
            if s > 0 {
                us.push(t.elapsed().as_secs_f64() / calls as f64 * 1e6);
            }
        }
    });
    let (min, med) = min_median(&mut us);
    println!(
        "{name:<28} threads {threads}: min {min:>10.1} us  median {med:>10.1} us  {:>7.1} M bonds/s",
        bonds as f64 / med
    );
}

fn benches() {
    for n in [100usize, 300, 1000] {
        let mut body = grid_body(n);
        let bonds = body.n_bonds();
        let (samples, calls) = if n == 1000 { (10, 1) } else { (20, 2000 / n) };
        for threads in [1, 2] {
            measure(
                &format!("bond_pass/{n}x{n}"),
                threads,
                bonds,
                samples,
                calls,
                || body.compute_forces(),
            );
        }
    }
    let mut body = paper_body();
    let bonds = body.n_bonds();
    for threads in [1, 2] {
        measure(
            "adr_iteration/56x100_paper",
            threads,
            bonds,
            20,
            100,
            || body.iterate(1),
        );
    }
}

/// Interleaved min/median probe (see the module doc).
fn quick() {
    let pools: Vec<_> = [1usize, 2]
        .iter()
        .map(|&t| pdnsm::par::Team::new(t).unwrap())
        .collect();
    let mut paper: Vec<PdBody> = pools.iter().map(|_| paper_body()).collect();
    let mut bigs: Vec<PdBody> = pools.iter().map(|_| grid_body(300)).collect();
    let reps: usize = std::env::var("PDNSM_QUICK_REPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(15);
    // CPU time of the calling thread (ns), robust to other processes on a shared machine.
    let cpu = || -> f64 {
        std::fs::read_to_string("/proc/thread-self/schedstat")
            .ok()
            .and_then(|s| s.split_whitespace().next()?.parse().ok())
            .unwrap_or(0.0)
    };
    let mut c_paper = vec![Vec::new(); pools.len()];
    let mut t_paper = vec![Vec::new(); pools.len()];
    let mut t_big = vec![Vec::new(); pools.len()];
    for _ in 0..reps {
        for (i, pool) in pools.iter().enumerate() {
            pool.install(|| {
                let (t, c) = (Instant::now(), cpu());
                for _ in 0..400 {
                    paper[i].iterate(1);
                }
                t_paper[i].push(t.elapsed().as_secs_f64() / 400.0 * 1e6);
                c_paper[i].push((cpu() - c) / 400.0 * 1e-3);
                let t = Instant::now();
                for _ in 0..10 {
                    bigs[i].compute_forces();
                }
                t_big[i].push(t.elapsed().as_secs_f64() / 10.0 * 1e6);
            });
        }
    }
    let stats = |v: &mut Vec<f64>| min_median(v);
    for i in 0..pools.len() {
        let (pmin, pmed) = stats(&mut t_paper[i]);
        let (cmin, _) = stats(&mut c_paper[i]);
        let (bmin, bmed) = stats(&mut t_big[i]);
        let bonds = bigs[i].n_bonds() as f64;
        println!(
            "threads {}: paper iterate(1) min {pmin:.1} med {pmed:.1} us (cpu of caller {cmin:.1}) | 300x300 pass min {bmin:.0} med {bmed:.0} us = {:.0} M/s (best), {:.0} M/s (median)",
            i + 1,
            bonds / bmin,
            bonds / bmed
        );
    }
}

fn main() {
    if std::env::var_os("PDNSM_QUICK").is_some() {
        quick();
        return;
    }
    benches();
}
