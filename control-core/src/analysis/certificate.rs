//! The stiffness-feedback certificate: the corollary of Theorem 4-2 (4.14). The master
//! `M·ẍ + B·ẋ + K_m(f_e)·x = f_h` with `K_min ≤ K_m ≤ K_max` is uniformly asymptotically
//! stable for any variation of K_m — any payload, delay or nonlinearity — when
//! `B² − 4·M·K_max > 0` (every frozen K overdamped).

/// The operator's hand as a mass–damper–spring gripping the handle, per axis kind.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct HandModel {
    /// Hand mass on the translation axes, kg.
    pub mass_kg: f64,
    /// Hand damping on the translation axes, N·s/m.
    pub damping_n_s_per_m: f64,
    /// Hand stiffness on the translation axes, N/m.
    pub stiffness_n_per_m: f64,
    /// Hand inertia on the rotation axes, kg·m².
    pub inertia_kg_m2: f64,
    /// Hand damping on the rotation axes, N·m·s/rad.
    pub damping_nm_s_per_rad: f64,
    /// Hand stiffness on the rotation axes, N·m/rad.
    pub stiffness_nm_per_rad: f64,
}

impl Default for HandModel {
    /// A relaxed fingertip grip (assumed): 0.3 kg, 8 N·s/m, 150 N/m; 1e-4 kg·m², 0.05 N·m·s/rad,
    /// 1 N·m/rad.
    fn default() -> Self {
        Self {
            mass_kg: 0.3,
            damping_n_s_per_m: 8.0,
            stiffness_n_per_m: 150.0,
            inertia_kg_m2: 1e-4,
            damping_nm_s_per_rad: 0.05,
            stiffness_nm_per_rad: 1.0,
        }
    }
}

/// The certificate of one joystick axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisCertificate {
    /// `B² − 4·M·K_max` of the master alone (N²·s²/m² or N²·m²·s²/rad²).
    pub margin: f64,
    /// The same with the hand added: `(B + B_h)² − 4·(M + M_h)·(K_max + K_h)`.
    pub margin_with_hand: f64,
    /// Both margins positive.
    pub certified: bool,
    /// The largest K_max that keeps both margins positive.
    pub largest_certified_k_max: f64,
}

/// (4.14) for an axis with master mass (or inertia) `mass`, damping `damping` and highest
/// stiffness `k_max`, alone and with the hand's `(mass, damping, stiffness)` added.
pub fn certify_axis(mass: f64, damping: f64, k_max: f64, hand: (f64, f64, f64)) -> AxisCertificate {
    let (hm, hb, hk) = hand;
    let margin = damping * damping - 4.0 * mass * k_max;
    let margin_with_hand = (damping + hb).powi(2) - 4.0 * (mass + hm) * (k_max + hk);
    let alone = damping * damping / (4.0 * mass);
    let with_hand = (damping + hb).powi(2) / (4.0 * (mass + hm)) - hk;
    AxisCertificate {
        margin,
        margin_with_hand,
        certified: margin > 0.0 && margin_with_hand > 0.0,
        largest_certified_k_max: alone.min(with_hand).max(0.0),
    }
}
