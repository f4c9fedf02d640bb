//! End-to-end forecasts (`Engine::predict`, scene copy included) for every model precision on the committed AV1
//! and synthetic fixture scenes and on tiled synthetic scenes of about 1x, 2x, 4x and 8x the points
//! (docs/PERFORMANCE.md). `cargo bench -p tpcn-benches --bench predict`.

mod common;

use criterion::{BenchmarkId, Criterion, Throughput};

fn main() {
    let mut c = Criterion::default().configure_from_args();
    let models = common::models();
    let scenes: Vec<(String, common::Insts)> =
        common::scenes().iter().map(|(n, s)| (n.clone(), common::insts(s))).collect();
    let mut engine = common::ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core: Box<tpcn::Scene> = Box::default();
    for (label, bytes) in &models {
        let model = tpcn::Model::from_bytes(bytes).expect("model");
        let mut g = c.benchmark_group(format!("predict/{label}"));
        for (name, scene) in &scenes {
            common::fill(scene, &mut core);
            let points = engine.predict(&model, &core).expect("forecast").counters.points_used;
            g.throughput(Throughput::Elements(points as u64));
            g.bench_function(BenchmarkId::new(name.as_str(), format!("{points}pts")), |b| {
                b.iter(|| {
                    common::fill(scene, &mut core);
                    let p = engine.predict(&model, &core).expect("forecast");
                    criterion::black_box(p.agents.len())
                })
            });
        }
        g.finish();
    }
    c.final_summary();
}
