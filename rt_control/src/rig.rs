//! An in-process robot: the CANopen [`DriveSet`] on in-memory buses ([`MemoryBus`]) with one
//! [`BusEmulator`] per bus of the hardware map answering on the same buses.
//!
//! Used where no CAN and no second process is wanted: `rt_control --transport memory`,
//! `rodyman bench loop`, and the zero-allocation test. Every frame goes through the real codec,
//! master state machine and emulated CiA 402 drives; only the wire is memory. Each
//! [`Drives::poll`] first lets the emulators answer the frames the master sent in the previous
//! cycle (SYNC, RPDOs) as real drives would within the period, then drains the master's side.

use crate::can::emulator::{initial_posture, BusEmulator, DriveDynamics};
use crate::can::{CanFrame, CanTransport, DriveSet, MemoryBus, MemoryEndpoint};
use crate::hardware::{DriveFeedback, Drives, EnableStatus, WriteError, DRIVES};
use hw_config::map::HardwareMap;

/// Building the rig failed.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The drive set refused the map.
    #[error("drive set: {0}")]
    Drives(#[from] crate::can::DriveError),
    /// An emulator refused the map.
    #[error("drive emulator: {0}")]
    Emulator(#[from] crate::can::emulator::EmulatorError),
}

/// The master's drive set plus emulated drives, all in this process.
#[derive(Debug)]
pub struct EmulatedRig {
    master: DriveSet<MemoryEndpoint>,
    emulators: Vec<(MemoryEndpoint, BusEmulator)>,
    start_ns: u64,
    period_ns: u64,
}

impl EmulatedRig {
    /// Drives of `map` standing at the map's natural posture (neck at 0).
    pub fn new(map: &HardwareMap) -> Result<Self, RigError> {
        Self::at(map, &initial_posture(map))
    }

    /// Drives of `map` standing at `q0`.
    pub fn at(map: &HardwareMap, q0: &[f64; DRIVES]) -> Result<Self, RigError> {
        let mut master_ends = Vec::with_capacity(map.buses.len());
        let mut emulators = Vec::with_capacity(map.buses.len());
        for bus in 0..map.buses.len() {
            let wire = MemoryBus::new();
            master_ends.push(wire.endpoint());
            let emu = BusEmulator::from_map(map, bus, q0, DriveDynamics::default())?;
            emulators.push((wire.endpoint(), emu));
        }
        Ok(EmulatedRig {
            master: DriveSet::new(map, master_ends)?,
            emulators,
            start_ns: ipc_schema::monotonic_ns(),
            period_ns: (map.period() * 1e9) as u64,
        })
    }

    /// The master side.
    pub fn master(&self) -> &DriveSet<MemoryEndpoint> {
        &self.master
    }

    /// The emulated buses (for fault injection).
    pub fn emulators_mut(&mut self) -> &mut [(MemoryEndpoint, BusEmulator)] {
        &mut self.emulators
    }

    /// The emulated drive of joint `joint`.
    pub fn emulated_drive_mut(
        &mut self,
        joint: usize,
    ) -> Option<&mut crate::can::emulator::EmulatedDrive> {
        self.emulators
            .iter_mut()
            .find_map(|(_, e)| e.drive_for_joint_mut(joint))
    }

    /// Lets every emulated drive answer what is on its bus; emulated time advances one period
    /// per cycle (so tests do not depend on the wall clock).
    fn serve(&mut self, cycle: u64) {
        let now = self.start_ns + cycle * self.period_ns;
        for (end, emu) in self.emulators.iter_mut() {
            // Answers go out after the whole inbox is handled, as a drive answers at SYNC.
            let mut answers: heapless::Vec<CanFrame, 64> = heapless::Vec::new();
            while let Ok(Some(frame)) = end.recv() {
                emu.on_frame(&frame, &mut |f: &CanFrame| {
                    let _ = answers.push(*f);
                });
                if answers.is_full() {
                    for f in answers.iter() {
                        let _ = end.send(f);
                    }
                    answers.clear();
                }
            }
            emu.tick(now, &mut |f: &CanFrame| {
                let _ = answers.push(*f);
            });
            for f in answers.iter() {
                let _ = end.send(f);
            }
        }
    }
}

impl Drives for EmulatedRig {
    fn start(&mut self, cycle: u64) {
        Drives::start(&mut self.master, cycle);
    }

    fn poll(&mut self, cycle: u64) {
        self.serve(cycle);
        Drives::poll(&mut self.master, cycle);
    }

    fn enable_step(&mut self, cycle: u64) -> EnableStatus {
        Drives::enable_step(&mut self.master, cycle)
    }

    fn write(&mut self, q_cmd: &[f64; DRIVES], cycle: u64) -> Result<(), WriteError> {
        Drives::write(&mut self.master, q_cmd, cycle)
    }

    fn feedback(&self, joint: usize) -> DriveFeedback {
        Drives::feedback(&self.master, joint)
    }

    fn quick_stop(&mut self, cycle: u64) {
        Drives::quick_stop(&mut self.master, cycle);
    }

    fn disable(&mut self, cycle: u64) {
        Drives::disable(&mut self.master, cycle);
    }
}
