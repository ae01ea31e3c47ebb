//! MATRIX re-planning latency (CPU): APP + ATG for a scene with 10 known obstacles.
//!
//! Fixture: `vigil::matrix::sim::ReplanCase` — a seeded random point-to-point scene
//! (300 m × 300 m, 10 ellipsoid obstacles with centre σ = 0.3 m), the vehicle at the start
//! at 10 m/s, at least one leg needing a detour. Target (issue 7): ≤ 50 ms.
//!
//! * `replan/<planner>`  — `Adm::plan`: APP (`plan_route`, detours + shortcut, safe sets)
//!   and ATG (`fit`: Bézier corners, speed profile, post-fit obstacle check), with ADM's
//!   lead-in / attempt logic, exactly as the closed loop calls it
//! * `app/<planner>`     — `plan_route` alone
//! * `atg/fit`           — `fit` alone on the RRT plan's waypoints
//!
//! Throughput is in obstacles per second.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use vigil::matrix::app::{plan_route, PlannerKind};
use vigil::matrix::atg::fit;
use vigil::matrix::sim::ReplanCase;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("matrix");
    g.throughput(Throughput::Elements(10));
    for planner in [PlannerKind::Rrt, PlannerKind::Voronoi] {
        let case = ReplanCase::new(10, planner);
        g.bench_function(format!("replan/{}", planner.name()), |b| {
            b.iter(|| case.replan().unwrap())
        });
        let lead = {
            let h = case.pose.heading;
            let l = case.pose.speed * case.adm.cfg.lead_time * 1.5;
            [
                case.pose.p[0] + l * h.cos(),
                case.pose.p[1] + l * h.sin(),
                case.pose.p[2],
            ]
        };
        g.bench_function(format!("app/{}", planner.name()), |b| {
            b.iter(|| {
                plan_route(
                    case.pose.p,
                    Some(lead),
                    case.adm.remaining(),
                    &case.obstacles,
                    &case.app,
                    7,
                )
                .unwrap()
            })
        });
        if planner == PlannerKind::Rrt {
            let plan = plan_route(
                case.pose.p,
                Some(lead),
                case.adm.remaining(),
                &case.obstacles,
                &case.app,
                7,
            )
            .unwrap();
            let regions: Vec<_> = case
                .obstacles
                .iter()
                .map(|o| o.safety_region(case.app.margin, case.app.n_sigma))
                .collect();
            g.bench_function("atg/fit", |b| {
                b.iter(|| {
                    fit(
                        &plan.waypoints,
                        &case.limits,
                        case.pose.speed,
                        0.0,
                        &regions,
                        &case.atg,
                    )
                    .unwrap()
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
