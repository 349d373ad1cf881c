//! Print a trial archive's events and every Nth period as text:
//! `cargo run -p hilrig-archive --example dump_trial -- FILE.mcap [N]`.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: dump_trial FILE.mcap [EVERY_NTH]")?;
    let every: usize = args.next().map_or(Ok(100), |n| n.parse())?;
    let a = hilrig_archive::read_trial(&path)?;
    for e in &a.events {
        println!(
            "{:>9.3} s  {:<16} {}",
            e.t_sim_ns as f64 * 1e-9,
            e.kind,
            e.detail
        );
    }
    println!("t_s roll pitch yaw | p q r | pwm1-4 | torque | armed | estimate roll pitch yaw");
    for p in a.periods.iter().step_by(every.max(1)) {
        let e = p.truth.euler_deg;
        let w = p.truth.omega_rad_s;
        let (pwm, tau, armed, est) =
            p.actuators
                .as_ref()
                .map_or(([0; 4], [0.0; 3], false, [0.0; 3]), |r| {
                    (
                        r.pwm,
                        r.torque_nm,
                        r.armed,
                        euler_deg(r.q_est.map(f64::from)),
                    )
                });
        println!(
            "{:.3} {:7.2} {:7.2} {:7.2} | {:6.2} {:6.2} {:6.2} | {:?} | {:.4} {:.4} {:.4} | {} | {:7.2} {:7.2} {:7.2}",
            p.t_sim_ns as f64 * 1e-9,
            e[0],
            e[1],
            e[2],
            w[0],
            w[1],
            w[2],
            pwm,
            tau[0],
            tau[1],
            tau[2],
            armed,
            est[0],
            est[1],
            est[2]
        );
    }
    Ok(())
}

/// ZYX Euler angles (roll, pitch, yaw) of a body → world quaternion, degrees.
fn euler_deg(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw].map(f64::to_degrees)
}
