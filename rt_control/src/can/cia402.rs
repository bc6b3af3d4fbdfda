//! The CiA 402 drive state machine: statusword decoding, controlword commands, the drive-side
//! transitions (used by the emulator) and the master's walk toward Operation Enabled (used by
//! [`super::DriveSet::enable_step`]).
//!
//! Bit patterns follow CiA 402 (IEC 61800-7-201) section "device control": the statusword's bits
//! 0-3, 5 and 6 name the state, the controlword's bits 0-3 and 7 the command.

/// States of the CiA 402 power drive state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Cia402State {
    /// Initialising; no power stage command accepted (statusword `x0xx 0000`).
    #[default]
    NotReadyToSwitchOn,
    /// Initialised, power stage off (`x1xx 0000`).
    SwitchOnDisabled,
    /// Ready, waiting for switch on (`x01x 0001`).
    ReadyToSwitchOn,
    /// Power stage on, no torque (`x01x 0011`).
    SwitchedOn,
    /// Power stage on, following the target position (`x01x 0111`).
    OperationEnabled,
    /// Quick stop ramp running or done, holding (`x00x 0111`).
    QuickStopActive,
    /// Reacting to a fault (`x0xx 1111`).
    FaultReactionActive,
    /// Faulted, power stage off; leaves only by fault reset (`x0xx 1000`).
    Fault,
}

/// Statusword bits (CiA 402 object 0x6041).
pub mod statusword {
    /// Ready to switch on.
    pub const READY_TO_SWITCH_ON: u16 = 1 << 0;
    /// Switched on.
    pub const SWITCHED_ON: u16 = 1 << 1;
    /// Operation enabled.
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    /// Fault.
    pub const FAULT: u16 = 1 << 3;
    /// Voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Quick stop (active low: 0 = quick stop active).
    pub const QUICK_STOP: u16 = 1 << 5;
    /// Switch on disabled.
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    /// Warning.
    pub const WARNING: u16 = 1 << 7;
    /// Remote: the drive takes commands from the bus.
    pub const REMOTE: u16 = 1 << 9;
    /// Target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Internal limit active (the target was clamped to a position or velocity limit).
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// CSP: the drive follows the target position (0 = target ignored).
    pub const CSP_FOLLOWING: u16 = 1 << 12;
    /// CSP: following error.
    pub const CSP_FOLLOWING_ERROR: u16 = 1 << 13;
    /// The three manufacturer-specific bits (8, 14, 15) that carry the SYNC counter echo.
    pub const SYNC_ECHO_MASK: u16 = (1 << 8) | (1 << 14) | (1 << 15);

    /// Packs `counter mod 8` into bits 8, 14 and 15.
    pub const fn sync_echo_bits(counter: u8) -> u16 {
        let c = (counter & 7) as u16;
        ((c & 1) << 8) | (((c >> 1) & 1) << 14) | (((c >> 2) & 1) << 15)
    }

    /// Reads the SYNC counter echo (0..8) from bits 8, 14 and 15.
    pub const fn sync_echo(sw: u16) -> u8 {
        (((sw >> 8) & 1) | (((sw >> 14) & 1) << 1) | (((sw >> 15) & 1) << 2)) as u8
    }
}

/// A statusword whose state bits match no CiA 402 state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("statusword {0:#06x} names no CiA 402 state")]
pub struct InvalidStatusword(pub u16);

impl Cia402State {
    /// Decodes the state from a statusword (the masks of CiA 402 table "state coding").
    pub fn from_statusword(sw: u16) -> Result<Self, InvalidStatusword> {
        // Bits 0-3 and 6 first (the x0xx/x1xx patterns), then bit 5 for the 0x6F patterns.
        match sw & 0x4F {
            0x00 => return Ok(Cia402State::NotReadyToSwitchOn),
            0x40 => return Ok(Cia402State::SwitchOnDisabled),
            0x0F => return Ok(Cia402State::FaultReactionActive),
            0x08 => return Ok(Cia402State::Fault),
            _ => {}
        }
        match sw & 0x6F {
            0x21 => Ok(Cia402State::ReadyToSwitchOn),
            0x23 => Ok(Cia402State::SwitchedOn),
            0x27 => Ok(Cia402State::OperationEnabled),
            0x07 => Ok(Cia402State::QuickStopActive),
            _ => Err(InvalidStatusword(sw)),
        }
    }

    /// The state bits of the statusword (bits 0-3, 5, 6; voltage-enabled where the power stage
    /// is on). Other bits are the caller's.
    pub const fn statusword_bits(self) -> u16 {
        use statusword::*;
        match self {
            Cia402State::NotReadyToSwitchOn => 0,
            Cia402State::SwitchOnDisabled => SWITCH_ON_DISABLED,
            Cia402State::ReadyToSwitchOn => QUICK_STOP | READY_TO_SWITCH_ON,
            Cia402State::SwitchedOn => {
                QUICK_STOP | VOLTAGE_ENABLED | READY_TO_SWITCH_ON | SWITCHED_ON
            }
            Cia402State::OperationEnabled => {
                QUICK_STOP | VOLTAGE_ENABLED | READY_TO_SWITCH_ON | SWITCHED_ON | OPERATION_ENABLED
            }
            Cia402State::QuickStopActive => {
                VOLTAGE_ENABLED | READY_TO_SWITCH_ON | SWITCHED_ON | OPERATION_ENABLED
            }
            Cia402State::FaultReactionActive => {
                VOLTAGE_ENABLED | READY_TO_SWITCH_ON | SWITCHED_ON | OPERATION_ENABLED | FAULT
            }
            Cia402State::Fault => FAULT,
        }
    }

    /// True in Fault and Fault Reaction Active.
    pub const fn is_fault(self) -> bool {
        matches!(self, Cia402State::Fault | Cia402State::FaultReactionActive)
    }

    /// Short name for logs and JSON.
    pub const fn name(self) -> &'static str {
        match self {
            Cia402State::NotReadyToSwitchOn => "not_ready_to_switch_on",
            Cia402State::SwitchOnDisabled => "switch_on_disabled",
            Cia402State::ReadyToSwitchOn => "ready_to_switch_on",
            Cia402State::SwitchedOn => "switched_on",
            Cia402State::OperationEnabled => "operation_enabled",
            Cia402State::QuickStopActive => "quick_stop_active",
            Cia402State::FaultReactionActive => "fault_reaction_active",
            Cia402State::Fault => "fault",
        }
    }
}

/// Controlword values (CiA 402 object 0x6040) of the device-control commands.
pub mod controlword {
    /// Shutdown: to Ready to Switch On (`0xxx x110`).
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on: to Switched On (`0xxx 0111`). Also "disable operation" from Operation Enabled.
    pub const SWITCH_ON: u16 = 0x0007;
    /// Disable operation (same bits as switch on).
    pub const DISABLE_OPERATION: u16 = 0x0007;
    /// Enable operation: to Operation Enabled (`0xxx 1111`).
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Disable voltage: to Switch On Disabled (`0xxx xx0x`).
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop (`0xxx x01x`).
    pub const QUICK_STOP: u16 = 0x0002;
    /// Fault reset: a rising edge of bit 7.
    pub const FAULT_RESET: u16 = 0x0080;
}

/// The device-control command a controlword carries, as a drive reads it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// Bit 1 clear.
    DisableVoltage,
    /// Bit 1 set, bit 2 clear.
    QuickStop,
    /// Bits 1, 2 set, bit 0 clear.
    Shutdown,
    /// Bits 0-2 set, bit 3 clear (switch on / disable operation).
    SwitchOn,
    /// Bits 0-3 set.
    EnableOperation,
}

impl Command {
    /// Decodes bits 0-3 (bit 7, fault reset, is an edge and handled by [`drive_transition`]).
    pub const fn from_controlword(cw: u16) -> Command {
        if cw & 0x2 == 0 {
            Command::DisableVoltage
        } else if cw & 0x4 == 0 {
            Command::QuickStop
        } else if cw & 0x1 == 0 {
            Command::Shutdown
        } else if cw & 0x8 == 0 {
            Command::SwitchOn
        } else {
            Command::EnableOperation
        }
    }
}

/// The drive side: the state after receiving controlword `cw` in `state`, the previous
/// controlword being `prev_cw` (for the fault-reset edge). One transition per controlword, as
/// CiA 402 numbers them (2 to 12, 15, 16); fault transitions (13, 14) are the drive's own.
///
/// Quick stop follows option code 6 (0x605A): ramp down and stay in Quick Stop Active holding
/// position, which is what an arm without brakes on every axis needs.
pub const fn drive_transition(state: Cia402State, prev_cw: u16, cw: u16) -> Cia402State {
    use Cia402State::*;
    let reset_edge = cw & controlword::FAULT_RESET != 0 && prev_cw & controlword::FAULT_RESET == 0;
    match state {
        // The drive leaves Not Ready on its own after initialising.
        NotReadyToSwitchOn | FaultReactionActive => state,
        Fault => {
            if reset_edge {
                SwitchOnDisabled // 15
            } else {
                Fault
            }
        }
        SwitchOnDisabled => match Command::from_controlword(cw) {
            Command::Shutdown => ReadyToSwitchOn, // 2
            _ => SwitchOnDisabled,
        },
        ReadyToSwitchOn => match Command::from_controlword(cw) {
            Command::SwitchOn | Command::EnableOperation => SwitchedOn, // 3
            Command::DisableVoltage | Command::QuickStop => SwitchOnDisabled, // 7
            Command::Shutdown => ReadyToSwitchOn,
        },
        SwitchedOn => match Command::from_controlword(cw) {
            Command::EnableOperation => OperationEnabled, // 4
            Command::Shutdown => ReadyToSwitchOn,         // 6
            Command::DisableVoltage | Command::QuickStop => SwitchOnDisabled, // 10
            Command::SwitchOn => SwitchedOn,
        },
        OperationEnabled => match Command::from_controlword(cw) {
            Command::SwitchOn => SwitchedOn,             // 5
            Command::Shutdown => ReadyToSwitchOn,        // 8
            Command::DisableVoltage => SwitchOnDisabled, // 9
            Command::QuickStop => QuickStopActive,       // 11
            Command::EnableOperation => OperationEnabled,
        },
        QuickStopActive => match Command::from_controlword(cw) {
            Command::DisableVoltage => SwitchOnDisabled,  // 12
            Command::EnableOperation => OperationEnabled, // 16
            _ => QuickStopActive,
        },
    }
}

/// The master side: the controlword that moves a drive in `state` one step toward Operation
/// Enabled, given the controlword sent last (`prev_cw`, for the fault-reset edge).
///
/// Fault is left by a rising edge of bit 7: the master alternates 0x0000 and 0x0080. Quick Stop
/// Active is left through Switch On Disabled (disable voltage), so that enabling always takes the
/// same path whatever the drive's quick-stop option code.
pub const fn enable_controlword(state: Cia402State, prev_cw: u16) -> u16 {
    use Cia402State::*;
    match state {
        NotReadyToSwitchOn | FaultReactionActive | QuickStopActive => controlword::DISABLE_VOLTAGE,
        Fault => {
            if prev_cw & controlword::FAULT_RESET != 0 {
                controlword::DISABLE_VOLTAGE
            } else {
                controlword::FAULT_RESET
            }
        }
        SwitchOnDisabled => controlword::SHUTDOWN,
        ReadyToSwitchOn => controlword::SWITCH_ON,
        SwitchedOn | OperationEnabled => controlword::ENABLE_OPERATION,
    }
}

/// The master side: the controlword that keeps a drive in `state` where it is, for a drive that
/// left Operation Enabled on its own (its quick-stop input, safe torque off, a local disable)
/// while the master was not enabling it. Sending Enable Operation there would undo the drive's
/// own stop (transitions 4 and 16) and jump it to a setpoint it no longer follows; a drive that
/// stopped itself is enabled again only through a fault reset and a new enable walk.
pub const fn hold_controlword(state: Cia402State) -> u16 {
    use Cia402State::*;
    match state {
        QuickStopActive => controlword::QUICK_STOP,
        SwitchedOn | OperationEnabled => controlword::SWITCH_ON,
        ReadyToSwitchOn => controlword::SHUTDOWN,
        NotReadyToSwitchOn | SwitchOnDisabled | FaultReactionActive | Fault => {
            controlword::DISABLE_VOLTAGE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Cia402State::*;

    const ALL: [Cia402State; 8] = [
        NotReadyToSwitchOn,
        SwitchOnDisabled,
        ReadyToSwitchOn,
        SwitchedOn,
        OperationEnabled,
        QuickStopActive,
        FaultReactionActive,
        Fault,
    ];

    #[test]
    fn every_state_decodes_from_its_own_statusword_bits_whatever_the_other_bits() {
        use statusword::*;
        let extra = [
            0,
            WARNING | REMOTE | TARGET_REACHED,
            SYNC_ECHO_MASK | INTERNAL_LIMIT | CSP_FOLLOWING,
        ];
        for s in ALL {
            for e in extra {
                assert_eq!(
                    Cia402State::from_statusword(s.statusword_bits() | e),
                    Ok(s),
                    "{s:?} {e:#x}"
                );
            }
        }
    }

    #[test]
    fn the_hold_controlword_leaves_every_state_but_operation_enabled_where_it_is() {
        // Checked against the drive-side transitions: holding never enables, never resets.
        for s in ALL {
            let cw = hold_controlword(s);
            assert_eq!(cw & controlword::FAULT_RESET, 0, "{s:?}: no fault reset");
            let after = drive_transition(s, controlword::ENABLE_OPERATION, cw);
            if s == OperationEnabled {
                assert_eq!(after, SwitchedOn, "disable operation (transition 5)");
            } else {
                assert_eq!(after, s, "{s:?} held with {cw:#06x}");
            }
        }
    }

    #[test]
    fn statusword_bits_match_the_cia402_table() {
        // Literal values of the CiA 402 state coding (bits 0-6), voltage-enabled where on.
        assert_eq!(SwitchOnDisabled.statusword_bits(), 0x0040);
        assert_eq!(ReadyToSwitchOn.statusword_bits(), 0x0021);
        assert_eq!(SwitchedOn.statusword_bits(), 0x0033);
        assert_eq!(OperationEnabled.statusword_bits(), 0x0037);
        assert_eq!(QuickStopActive.statusword_bits(), 0x0017);
        assert_eq!(FaultReactionActive.statusword_bits(), 0x001F);
        assert_eq!(Fault.statusword_bits(), 0x0008);
    }

    #[test]
    fn a_statusword_with_an_impossible_pattern_is_a_typed_error() {
        // Ready to switch on and operation enabled without switched on: no such state.
        assert_eq!(
            Cia402State::from_statusword(0x0025),
            Err(InvalidStatusword(0x0025))
        );
        assert!(Cia402State::from_statusword(0x0003).is_err());
    }

    #[test]
    fn the_sync_echo_round_trips_through_the_manufacturer_bits_only() {
        for c in 0..=255u8 {
            let bits = statusword::sync_echo_bits(c);
            assert_eq!(bits & !statusword::SYNC_ECHO_MASK, 0);
            assert_eq!(
                statusword::sync_echo(bits | OperationEnabled.statusword_bits()),
                c & 7
            );
        }
    }

    #[test]
    fn the_master_walk_reaches_operation_enabled_from_switch_on_disabled_in_three_steps() {
        let mut s = SwitchOnDisabled;
        let mut cw = 0;
        let mut path = vec![s];
        for _ in 0..3 {
            let next = enable_controlword(s, cw);
            s = drive_transition(s, cw, next);
            cw = next;
            path.push(s);
        }
        assert_eq!(
            path,
            vec![
                SwitchOnDisabled,
                ReadyToSwitchOn,
                SwitchedOn,
                OperationEnabled
            ]
        );
    }

    #[test]
    fn fault_is_left_only_on_a_rising_edge_of_the_reset_bit() {
        // Holding bit 7 high does not reset twice; the master's alternation produces the edge.
        assert_eq!(drive_transition(Fault, 0x0080, 0x0080), Fault);
        assert_eq!(drive_transition(Fault, 0x0000, 0x0080), SwitchOnDisabled);
        let mut s = Fault;
        let mut cw = controlword::FAULT_RESET; // last sent had the bit high already
        let mut steps = 0;
        while s != OperationEnabled {
            let next = enable_controlword(s, cw);
            s = drive_transition(s, cw, next);
            cw = next;
            steps += 1;
            assert!(steps < 10, "walk from Fault did not converge");
        }
        // 0x0000, then the edge 0x0080, then shutdown, switch on, enable.
        assert_eq!(steps, 5);
    }

    #[test]
    fn quick_stop_holds_in_quick_stop_active_and_disable_voltage_leaves_it() {
        let s = drive_transition(
            OperationEnabled,
            controlword::ENABLE_OPERATION,
            controlword::QUICK_STOP,
        );
        assert_eq!(s, QuickStopActive);
        assert_eq!(
            drive_transition(s, controlword::QUICK_STOP, controlword::QUICK_STOP),
            QuickStopActive
        );
        assert_eq!(
            drive_transition(s, controlword::QUICK_STOP, controlword::DISABLE_VOLTAGE),
            SwitchOnDisabled
        );
        assert_eq!(
            enable_controlword(QuickStopActive, controlword::QUICK_STOP),
            controlword::DISABLE_VOLTAGE
        );
    }

    #[test]
    fn the_numbered_transitions_out_of_operation_enabled_follow_the_standard() {
        assert_eq!(
            drive_transition(OperationEnabled, 0x0F, controlword::DISABLE_OPERATION),
            SwitchedOn
        );
        assert_eq!(
            drive_transition(OperationEnabled, 0x0F, controlword::SHUTDOWN),
            ReadyToSwitchOn
        );
        assert_eq!(
            drive_transition(OperationEnabled, 0x0F, controlword::DISABLE_VOLTAGE),
            SwitchOnDisabled
        );
        assert_eq!(
            drive_transition(SwitchedOn, 0x07, controlword::SHUTDOWN),
            ReadyToSwitchOn
        );
        assert_eq!(
            drive_transition(SwitchedOn, 0x07, controlword::QUICK_STOP),
            SwitchOnDisabled
        );
        assert_eq!(
            drive_transition(ReadyToSwitchOn, 0x06, controlword::DISABLE_VOLTAGE),
            SwitchOnDisabled
        );
        // Enable operation straight from Switch On Disabled is refused (the walk must be taken).
        assert_eq!(
            drive_transition(SwitchOnDisabled, 0, controlword::ENABLE_OPERATION),
            SwitchOnDisabled
        );
    }
}
