//! Control periods per second: one IMU sample and one 10-substep step per period.
//!
//! Two clocks: `wall` is criterion's usual wall clock; `cpu` charges only the time the bench
//! thread actually ran (Linux `/proc/thread-self/schedstat`), which is the single-core rate
//! even on a machine shared with other jobs. schedstat is only brought up to date at scheduler
//! events (a few ms apart), so the `cpu` group takes flat samples of about a second each. Where
//! schedstat is missing it falls back to wall.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use plant_model::{
    ActuatorInput, ActuatorModel, Event, Plant, PlantConfig, Scenario, SensorParams,
};

const PERIODS: u64 = 1000;

fn config(actuator_model: ActuatorModel) -> PlantConfig {
    let mut scenario = Scenario::preset("paper-exp1").unwrap_or_default();
    scenario.duration_s = 1e6;
    scenario.events.push(Event::Turbulence {
        start_s: 0.0,
        duration_s: None,
        rms_torque_body_nm: [1e-3, 1e-3, 2e-4],
        correlation_time_s: 0.05,
    });
    PlantConfig {
        sensors: SensorParams::realistic(),
        actuator_model,
        scenario,
        substeps: 10,
        ..PlantConfig::default()
    }
}

/// Nanoseconds this thread has spent on a CPU.
fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

fn run_periods(plant: &mut Plant, model: ActuatorModel, hover: f64, periods: u64) {
    for _ in 0..periods {
        let imu = plant.sample_imu();
        // Cheap rate damping keeps the vehicle near hover for any run length.
        let roll = 0.5 * imu.gyro_rad_s[0];
        let pitch = 0.5 * imu.gyro_rad_s[1];
        let input = match model {
            ActuatorModel::Realistic => {
                ActuatorInput::Pwm([hover + pitch, hover + roll, hover - pitch, hover - roll])
            }
            ActuatorModel::Ideal => ActuatorInput::Torque([-1e-3 * roll, -1e-3 * pitch, 0.0]),
        };
        black_box(plant.step(black_box(input), 1e-3));
    }
}

fn periods(c: &mut Criterion) {
    let models = [
        ("realistic", ActuatorModel::Realistic),
        ("ideal", ActuatorModel::Ideal),
    ];
    let mut wall = c.benchmark_group("plant/wall");
    wall.throughput(Throughput::Elements(PERIODS));
    for (name, model) in models {
        let Ok(mut plant) = Plant::new(config(model), 1) else {
            return;
        };
        let hover = plant.hover_pwm_pct();
        wall.bench_function(format!("period_10_substeps_{name}"), |b| {
            b.iter(|| run_periods(&mut plant, model, hover, PERIODS));
        });
    }
    wall.finish();

    let mut cpu = c.benchmark_group("plant/cpu");
    cpu.throughput(Throughput::Elements(PERIODS))
        .sampling_mode(SamplingMode::Flat)
        .sample_size(10)
        .measurement_time(Duration::from_secs(15));
    for (name, model) in models {
        let Ok(mut plant) = Plant::new(config(model), 1) else {
            return;
        };
        let hover = plant.hover_pwm_pct();
        cpu.bench_function(format!("period_10_substeps_{name}"), |b| {
            b.iter_custom(|iters| {
                let (wall, cpu) = (Instant::now(), thread_cpu_ns());
                run_periods(&mut plant, model, hover, iters * PERIODS);
                match (cpu, thread_cpu_ns()) {
                    (Some(a), Some(b)) if b > a => Duration::from_nanos(b - a),
                    _ => wall.elapsed(),
                }
            });
        });
    }
    cpu.finish();
}

criterion_group!(benches, periods);
criterion_main!(benches);
