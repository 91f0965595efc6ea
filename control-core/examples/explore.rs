use control_core::description::MachineFile;
use control_core::machine::Arm;
use control_core::sim::{Environment, MachineSim, Sensors};
fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let machine_path = &args[0];
    let joint: usize = args[1].parse().unwrap();
    let amp: f64 = args[2].parse().unwrap();
    let text = std::fs::read_to_string(machine_path).unwrap();
    let base = toml::from_str::<MachineFile>(&text)
        .unwrap()
        .into_machine()
        .unwrap();
    for gain in [0.05f64, 0.1] {
        for pfb in [0.004f64, 0.008, 0.012] {
            for rfb in [0.0f64, 0.25, 0.5, 1.0, 2.0, 3.0] {
                let mut m = base.clone();
                m.drives[joint].servo_gain_per_rad = gain.to_degrees();
                m.drives[joint].servo_pressure_feedback_per_pa = pfb * 1e-6;
                m.drives[joint].servo_rate_feedback = rfb;
                let mut worst = (0.0f64, 0usize, 0.0f64);
                for &(q_off, payload) in &[
                    (-0.6f64, 0.0f64),
                    (0.0, 0.0),
                    (0.5, 0.0),
                    (0.0, 2000.0),
                    (-0.6, 2000.0),
                ] {
                    let (chain, mut q0) = match &m.arm {
                        Arm::FellerBuncher(arm) => (arm.chain().links.to_vec(), m.home_rad()),
                        Arm::Excavator(arm) => (arm.chain().links.to_vec(), m.home_rad()),
                    };
                    let _ = &chain;
                    q0[joint] = (q0[joint] + q_off).clamp(
                        m.joints[joint].limit.min_rad + 0.2,
                        m.joints[joint].limit.max_rad - 0.2,
                    );
                    let (maxrate, flips, maxp) = match &m.arm {
                        Arm::FellerBuncher(arm) => run::<5>(
                            &m,
                            *arm.chain(),
                            q0.try_into().unwrap(),
                            joint,
                            amp,
                            payload,
                        ),
                        Arm::Excavator(arm) => run::<4>(
                            &m,
                            *arm.chain(),
                            q0.try_into().unwrap(),
                            joint,
                            amp,
                            payload,
                        ),
                    };
                    if maxrate > worst.0 {
                        worst.0 = maxrate;
                    }
                    worst.1 = worst.1.max(flips);
                    worst.2 = worst.2.max(maxp);
                }
                println!(
                    "gain {gain} pfb {pfb} rfb {rfb}: max rate {:.1} deg/s (ref {:.1}), rate reversals {}, max p {:.1} MPa",
                    worst.0.to_degrees(),
                    (amp / 0.5).to_degrees(),
                    worst.1,
                    worst.2 / 1e6
                );
            }
        }
    }
}

fn run<const N: usize>(
    m: &control_core::machine::Machine,
    chain: control_core::kinematics::DhChain<N>,
    q0: [f64; N],
    joint: usize,
    amp: f64,
    payload: f64,
) -> (f64, usize, f64) {
    let mut sim = MachineSim::new(m, chain, q0, Environment::empty(0.4), Sensors::ideal()).unwrap();
    sim.set_payload(payload);
    let mut flips = 0;
    let mut last = 0.0f64;
    let mut maxrate = 0.0f64;
    let mut maxp = 0.0f64;
    for k in 0..4000 {
        let t = k as f64 * 1e-3;
        let mut sp = q0;
        if t > 0.5 {
            sp[joint] += amp * ((t - 0.5) / 0.5).min(1.0);
        }
        if t > 2.5 {
            sp[joint] -= amp * ((t - 2.5) / 0.5).min(1.0);
        }
        sim.step(&sp, 1e-3).unwrap();
        let r = sim.joint_rates()[joint];
        if r.abs() > 0.02 && last.abs() > 0.02 && r.signum() != last.signum() {
            flips += 1;
        }
        if r.abs() > 0.02 {
            last = r;
        }
        maxrate = maxrate.max(r.abs());
        let p = sim.pressures_pa()[joint];
        maxp = maxp.max(p[0].max(p[1]));
    }
    (maxrate, flips, maxp)
}
