//! The safety functions of a live session, as a pure state machine over the caller's clock:
//! a latched e-stop (a reset unlatches it but does not restart: a separate enable is needed),
//! enable / disable, the deadman (released: halt and hold; held again: drive on) and the
//! operator's command timeout (input with the deadman held that goes silent for longer than
//! the timeout halts and holds, latched until the operator enables again — a lost stream
//! never restarts the machine by itself coming back), the halt on an unstable force loop
//! (the controller saw the reflected force oscillate: halted and held until the operator
//! enables again), and the machine's own faults — its link lost, its e-stop pressed, its
//! valves unpowered while driven, a restart — latched with their cause: valves neutral until
//! the operator enables again, which is refused while the cause persists.

/// Default operator command timeout, ns (100 ms).
pub const COMMAND_TIMEOUT_NS: u64 = 100_000_000;

/// What the session may do this tick.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SafetyState {
    /// E-stop latched: valves neutral.
    EStopped,
    /// Not enabled: hold position (valves drive the held set-points).
    Disabled,
    /// Enabled, but the operator's input is older than the timeout (or the deadman is
    /// released): halt smoothly and hold.
    TimedOut,
    /// Enabled, but the operator's stream went silent with the deadman held for longer than
    /// the timeout: halted smoothly and held until the operator enables again.
    StreamLost,
    /// Enabled, but the force reflection oscillated (the controller's
    /// `Flags::oscillating`): halted smoothly and held until the operator enables again.
    Unstable,
    /// The machine faulted ([`MachineFault`], latched): valves neutral until the operator
    /// enables again once the cause has gone.
    MachineFault,
    /// The operator drives.
    Running,
}

/// What the machine itself reported or failed to do (hardware backends).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, thiserror::Error)]
#[serde(rename_all = "snake_case")]
pub enum MachineFault {
    /// No authenticated sensor frame of the machine's shape for the watchdog time.
    #[error("the machine link was lost")]
    LinkLost,
    /// The machine's own e-stop is pressed (its status bit 1).
    #[error("the machine's own e-stop is pressed")]
    MachineEStop,
    /// The session drives the valves but the machine reports them unpowered (status bit 0).
    #[error("the machine reports its valves unpowered")]
    ValvesUnpowered,
    /// The machine's I/O computer restarted (a new epoch on its link).
    #[error("the machine's I/O computer restarted")]
    Restarted,
}

/// A refused request, with the reason.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SafetyRefusal {
    /// Enable while the e-stop is latched.
    #[error("the e-stop is latched: reset it first")]
    EStopLatched,
    /// Gains that break the stability certificate (4.14).
    #[error("the gains break the stability certificate (4.14)")]
    Uncertified,
    /// A felling-head action where there is no head among trees.
    #[error("this machine has no felling head among trees (a simulated feller-buncher's)")]
    NoHead,
    /// A fault this backend cannot take.
    #[error("this backend takes no injected faults (or holds too many)")]
    NotInjectable,
    /// A restart of a machine that is not simulated.
    #[error("only a simulated machine restarts")]
    NotRestartable,
    /// No free-motion model of that kind for this machine.
    #[error("this session has no free-motion model of that kind")]
    NoSuchModel,
    /// A reset or an enable of a machine that has fallen over.
    #[error("the machine has fallen over: its e-stop stays latched")]
    MachineFallen,
    /// Enable while the cause of a machine fault persists.
    #[error("{0}")]
    MachineFault(MachineFault),
}

/// The safety state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Safety {
    estop_latched: bool,
    enabled: bool,
    deadman: bool,
    last_operator_ns: Option<u64>,
    /// The operator's stream went silent with the deadman held: halted until enabled again.
    stream_lost: bool,
    /// The force loop oscillated: halted until enabled again.
    unstable: bool,
    /// The machine's fault, latched until enabled again.
    machine_fault: Option<MachineFault>,
    /// The machine's fault now, if one persists (an enable is refused).
    machine_fault_now: Option<MachineFault>,
    /// Operator input older than this halts, ns.
    pub command_timeout_ns: u64,
}

impl Default for Safety {
    /// Disabled, not latched, 100 ms timeout.
    fn default() -> Self {
        Self {
            estop_latched: false,
            enabled: false,
            deadman: false,
            last_operator_ns: None,
            stream_lost: false,
            unstable: false,
            machine_fault: None,
            machine_fault_now: None,
            command_timeout_ns: COMMAND_TIMEOUT_NS,
        }
    }
}

impl Safety {
    /// E-stop: latched, and disabled.
    pub fn estop(&mut self) {
        self.estop_latched = true;
        self.enabled = false;
    }

    /// The e-stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.estop_latched
    }

    /// Unlatches the e-stop; the session stays disabled.
    pub fn reset(&mut self) {
        self.estop_latched = false;
    }

    /// Enables (and clears a lost stream's, an unstable loop's or a machine fault's halt),
    /// unless the e-stop is latched or a machine fault's cause persists.
    pub fn enable(&mut self) -> Result<(), SafetyRefusal> {
        if self.estop_latched {
            return Err(SafetyRefusal::EStopLatched);
        }
        if let Some(fault) = self.machine_fault_now {
            return Err(SafetyRefusal::MachineFault(fault));
        }
        self.enabled = true;
        self.stream_lost = false;
        self.unstable = false;
        self.machine_fault = None;
        Ok(())
    }

    /// What the machine's side says this tick: `Some` latches that fault (the first one
    /// stays the one reported until an enable clears it), `None` says the cause is gone.
    pub fn machine_condition(&mut self, fault: Option<MachineFault>) {
        self.machine_fault_now = fault;
        if self.machine_fault.is_none() {
            self.machine_fault = fault;
        }
    }

    /// The latched machine fault, if any.
    pub fn machine_fault(&self) -> Option<MachineFault> {
        self.machine_fault
    }

    /// The force loop oscillated: halt and hold until [`Safety::enable`] (while enabled; a
    /// disabled or e-stopped session is halted already).
    pub fn loop_unstable(&mut self) {
        if self.enabled && !self.estop_latched {
            self.unstable = true;
        }
    }

    /// Disables.
    pub fn disable(&mut self) {
        self.enabled = false;
    }

    /// The operator's input arrived at `now_ns`, with the deadman held or not.
    pub fn operator_input(&mut self, now_ns: u64, deadman: bool) {
        self.last_operator_ns = Some(now_ns);
        self.deadman = deadman;
    }

    /// The state at `now_ns`; latches a lost stream (input with the deadman held, silent for
    /// longer than the timeout).
    pub fn state(&mut self, now_ns: u64) -> SafetyState {
        if self.estop_latched {
            return SafetyState::EStopped;
        }
        if self.machine_fault.is_some() {
            return SafetyState::MachineFault;
        }
        if !self.enabled {
            return SafetyState::Disabled;
        }
        let fresh = self
            .last_operator_ns
            .is_some_and(|at| now_ns.saturating_sub(at) <= self.command_timeout_ns);
        if self.deadman && !fresh && self.last_operator_ns.is_some() {
            self.stream_lost = true;
        }
        if self.unstable {
            SafetyState::Unstable
        } else if self.stream_lost {
            SafetyState::StreamLost
        } else if fresh && self.deadman {
            SafetyState::Running
        } else {
            SafetyState::TimedOut
        }
    }

    /// The operator's stream was lost (the halt holds until [`Safety::enable`]).
    pub fn stream_lost(&self) -> bool {
        self.stream_lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_machine_fault_latches_until_enabled_once_its_cause_is_gone() {
        let mut s = Safety::default();
        s.enable().ok();
        s.operator_input(0, true);
        assert_eq!(s.state(1), SafetyState::Running);
        s.machine_condition(Some(MachineFault::LinkLost));
        assert_eq!(s.state(2), SafetyState::MachineFault);
        s.machine_condition(Some(MachineFault::MachineEStop));
        assert_eq!(
            s.machine_fault(),
            Some(MachineFault::LinkLost),
            "the first cause"
        );
        assert_eq!(
            s.enable(),
            Err(SafetyRefusal::MachineFault(MachineFault::MachineEStop))
        );
        s.machine_condition(None);
        s.operator_input(3, true);
        assert_eq!(
            s.state(4),
            SafetyState::MachineFault,
            "the link back and fresh input do not restart"
        );
        s.enable().ok();
        assert_eq!(s.state(5), SafetyState::Running);
        assert_eq!(s.machine_fault(), None);
        s.machine_condition(Some(MachineFault::Restarted));
        s.estop();
        assert_eq!(s.state(6), SafetyState::EStopped);
    }

    #[test]
    fn the_estop_latches_and_a_reset_does_not_restart() {
        let mut s = Safety::default();
        assert_eq!(s.state(0), SafetyState::Disabled);
        s.enable().ok();
        s.operator_input(0, true);
        assert_eq!(s.state(50_000_000), SafetyState::Running);
        assert_eq!(s.state(100_000_001), SafetyState::StreamLost);
        s.operator_input(100_000_001, false);
        assert_eq!(
            s.state(100_000_002),
            SafetyState::StreamLost,
            "latched, deadman or not"
        );
        s.operator_input(100_000_003, true);
        assert_eq!(
            s.state(100_000_004),
            SafetyState::StreamLost,
            "the stream was lost with the deadman held: latched until enabled"
        );
        assert!(s.stream_lost());
        s.enable().ok();
        assert_eq!(s.state(100_000_004), SafetyState::Running);
        s.operator_input(100_000_005, false);
        assert_eq!(s.state(300_000_000), SafetyState::TimedOut, "released");
        s.operator_input(300_000_001, true);
        assert_eq!(
            s.state(300_000_002),
            SafetyState::Running,
            "a released deadman held again drives on"
        );
        s.operator_input(100_000_003, true);
        s.estop();
        assert_eq!(s.state(100_000_004), SafetyState::EStopped);
        assert_eq!(s.enable(), Err(SafetyRefusal::EStopLatched));
        s.reset();
        assert_eq!(s.state(100_000_005), SafetyState::Disabled);
        s.enable().ok();
        assert_eq!(s.state(100_000_006), SafetyState::Running);
    }

    #[test]
    fn an_unstable_loop_halts_until_enabled_again() {
        let mut s = Safety::default();
        s.loop_unstable();
        s.enable().ok();
        s.operator_input(0, true);
        assert_eq!(
            s.state(1),
            SafetyState::Running,
            "not latched while disabled"
        );
        s.loop_unstable();
        assert_eq!(s.state(2), SafetyState::Unstable);
        s.operator_input(3, true);
        assert_eq!(
            s.state(4),
            SafetyState::Unstable,
            "fresh input does not restart"
        );
        s.enable().ok();
        assert_eq!(s.state(5), SafetyState::Running);
        s.loop_unstable();
        s.estop();
        assert_eq!(s.state(6), SafetyState::EStopped);
    }
}
