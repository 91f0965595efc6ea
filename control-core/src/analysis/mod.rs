//! Stability and transparency analysis of the teleoperator (thesis chapters 3 and 4): the
//! general four-channel two-port, its named special cases, scattering passivity, loop gains
//! with Nyquist encirclement counts, and the stiffness-feedback certificate (4.14).

mod certificate;
mod rational;
mod twoport;

pub use certificate::{AxisCertificate, HandModel, certify_axis};
pub use rational::{Poly, Rational};
pub use twoport::{
    LoopVerdict, Structure, TwoPortParams, TwoPortResponse, encirclements_of_minus_one,
    encirclements_on_contour,
};
