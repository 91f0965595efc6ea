use control_core::description::MachineFile;
use control_core::machine::Arm;
use control_core::sim::{Environment, MachineSim, Sensors};
fn main() {
    let args: Vec<f64> = std::env::args().skip(1).map(|a| a.parse().unwrap()).collect();
    let (joint, amp, ramp) = (args[0] as usize, args[1], args[2]);
    let text = std::fs::read_to_string("../assets/machines/excavator-cat215.toml").unwrap();
    let base = toml::from_str::<MachineFile>(&text).unwrap().into_machine().unwrap();
    for hz in [0.8f64, 1.0, 1.5, 2.0] { for gain in [0.05f64, 0.1] { for pfb in [0.005f64, 0.012] { for rfb in [0.0f64, 0.5] {
        let mut m = base.clone();
        m.drives[joint].servo_gain_per_rad = gain.to_degrees();
        m.drives[joint].servo_pressure_feedback_per_pa = pfb * 1e-6;
        m.drives[joint].servo_rate_feedback = rfb;
        m.drives[joint].servo_reference_rad_per_s = hz * std::f64::consts::TAU;
        let Arm::Excavator(arm) = &m.arm else { panic!() };
        let q0: [f64; 4] = m.home_rad().try_into().unwrap();
        let mut sim = MachineSim::new(&m, *arm.chain(), q0, Environment::empty(0.1), Sensors::ideal()).unwrap();
        let dt = 1e-3;
        let (mut lead, mut maxq, mut minq_after, mut reached) = (f64::NEG_INFINITY, f64::NEG_INFINITY, f64::INFINITY, None);
        let target = q0[joint] + amp;
        for k in 0..5000 {
            let t = k as f64 * dt;
            let mut sp = q0;
            let s = ((t - 0.5) / ramp).clamp(0.0, 1.0);
            sp[joint] = q0[joint] + amp * s;
            sim.step(&sp, dt).unwrap();
            let q = sim.joints_rad()[joint];
            lead = lead.max((q - sp[joint]) * amp.signum());
            maxq = maxq.max((q - target) * amp.signum());
            if t > 0.5 + ramp { if reached.is_none() && (q - target).abs() < 0.05*amp.abs() { reached = Some(t - 0.5 - ramp); } }
            if t > 0.5 + ramp + 1.0 { minq_after = minq_after.min((q - target) * amp.signum()); }
        }
        println!("hz {hz} gain {gain} pfb {pfb} rfb {rfb}: lead {:.2} mrad, overshoot {:.2}, undershoot-after {:.2} mrad, reach(5%) {:?}", lead*1e3, maxq*1e3, -minq_after*1e3, reached.map(|r| (r*1000.0).round()/1000.0));
    }}}}
}
