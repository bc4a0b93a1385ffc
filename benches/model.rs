//! Throughput of the error model: exact chain evaluations per second on one core, and the Monte
//! Carlo budget (100 000 draws over the 161-point sweep) on all cores.
//!
//! `cargo bench --bench model`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;

use shaftcal::budget::{BudgetConfig, monte_carlo};
use shaftcal::sim::model::chain::{Carrier, Chain, ParamsArcsec, Pose};
use shaftcal::sim::model::sweep::{PitchGrid, Schedule};

fn chain_evaluations(c: &mut Criterion) {
    let params = ParamsArcsec {
        eps_beta_as: [1.0, 6.0],
        eps_gamma_as: [-2.0, 5.0],
        eps_theta_as: [3.0, 7.0],
        mount_ins_as: [2.0, -1.0, 4.0],
        mount_star_as: [-3.0, 2.0, 1.0],
        calib: [30.0, -20.0, 0.5],
    }
    .to_rad();
    let chain = Chain::new(&params, &Carrier::from_deg([5.0, -3.0, 40.0]));
    let poses = PitchGrid::default().poses(&Schedule::b());
    let mut g = c.benchmark_group("exact_chain");
    g.throughput(Throughput::Elements(poses.len() as u64));
    // The nav-frame errors in both directions (what sweeps and the Monte Carlo evaluate).
    g.bench_function("nav_errors_161_poses", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &poses {
                let e = chain.nav_errors(black_box(p));
                acc += e.e_a.z + e.e_b.x;
            }
            acc
        })
    });
    // Every output: both directions, Euler errors of both frames, the boresight LOS error.
    g.bench_function("full_eval_161_poses", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &poses {
                acc += chain.eval(black_box(p)).euler_s[0];
            }
            acc
        })
    });
    // Building the chain for new parameters (once per Monte Carlo draw) plus one pose.
    g.throughput(Throughput::Elements(1));
    g.bench_function("build_and_eval_one", |b| {
        let pose = Pose::from_deg(160.0, -160.0, 80.0);
        b.iter(|| Chain::new(black_box(&params), &Carrier::default()).nav_errors(&pose))
    });
    g.finish();
}

fn monte_carlo_budget(c: &mut Criterion) {
    let mut g = c.benchmark_group("monte_carlo");
    g.sample_size(10);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut cfg = BudgetConfig::default();
    cfg.monte_carlo.draws = 100_000;
    g.throughput(Throughput::Elements(cfg.monte_carlo.draws as u64));
    g.bench_with_input(
        BenchmarkId::new("100k_draws_161_points", threads),
        &threads,
        |b, &t| b.iter(|| monte_carlo::run(&cfg, t).heading_to_ins.p99),
    );
    g.finish();
}

criterion_group!(benches, chain_evaluations, monte_carlo_budget);
criterion_main!(benches);
