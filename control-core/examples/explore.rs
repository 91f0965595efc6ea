use control_core::description::MachineFile;
use control_core::machine::Arm;
use control_core::sim::{Environment, MachineSim, Sensors};
fn main() {
    let text = std::fs::read_to_string("../assets/machines/excavator-cat215.toml").unwrap();
    let m = toml::from_str::<MachineFile>(&text).unwrap().into_machine().unwrap();
    let Arm::Excavator(arm) = &m.arm else { panic!() };
    let q0: [f64; 4] = m.home_rad().try_into().unwrap();
    let t = std::time::Instant::now();
    let mut sim = MachineSim::new(&m, *arm.chain(), q0, Environment::empty(0.1), Sensors::new(1)).unwrap();
    for k in 0..100_000 {
        let sp = q0; let _ = k;
        std::hint::black_box(sim.measure());
        sim.step(&sp, 1e-3).unwrap();
    }
    println!("{:.2} us/tick", t.elapsed().as_secs_f64() / 100_000.0 * 1e6);
}
