//! Criterion benchmark of the PD bond-force pass (filled in with the PD engine).
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(_c: &mut Criterion) {}

criterion_group!(benches, bench);
criterion_main!(benches);
