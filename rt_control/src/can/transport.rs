//! Transports behind [`CanTransport`]: SocketCAN (real buses and vcan), and two stand-ins for
//! kernels without CAN: [`MemoryBus`] inside one process, [`ShmBus`] across processes over
//! iceoryx2 (DESIGN.md section 5). [`AnyTransport`] lets the 1 kHz loop hold one concrete type
//! per bus whatever the medium.
//!
//! Every `send`/`recv` is non-blocking and allocation-free; all memory (rings, sockets, iceoryx2
//! ports) is acquired in the constructors.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use socketcan::id::FdFlags;
use socketcan::{
    CanAnyFrame, CanDataFrame, CanFdFrame, CanFdSocket, EmbeddedFrame, Frame, Socket,
    SocketOptions, StandardId,
};

use super::frame::{fd_padded_len, CanFrame, CanTransport, TransportError, CAN_MAX_DATA};

// ------------------------------------------------------------------------------------------------
// MemoryBus
// ------------------------------------------------------------------------------------------------

/// Default endpoints of a [`MemoryBus`] (the master, the drive emulator, a monitor, a spare).
pub const MEMORY_BUS_ENDPOINTS: usize = 4;
/// Default frames each endpoint can hold from each other endpoint before sends fail.
pub const MEMORY_BUS_DEPTH: usize = 256;

/// A single-producer single-consumer ring of frames (one per ordered pair of endpoints).
///
/// Lock-free: the producer owns `head`, the consumer owns `tail`; a slot is written only while
/// the consumer cannot see it (between the producer's read of `tail` and its release store of
/// `head`) and read only while the producer cannot overwrite it.
struct Ring {
    slots: Box<[UnsafeCell<CanFrame>]>,
    head: AtomicUsize,
    tail: AtomicUsize,
}

// SAFETY: access to `slots` is partitioned between exactly one producer and one consumer by the
// head/tail protocol documented on `Ring` (each endpoint owns its producer and consumer roles and
// endpoints are not `Clone`); `CanFrame` is plain `Copy` data.
unsafe impl Sync for Ring {}

impl Ring {
    fn new(depth: usize) -> Self {
        Ring {
            slots: (0..depth)
                .map(|_| UnsafeCell::new(CanFrame::EMPTY))
                .collect(),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
        }
    }

    fn push(&self, f: &CanFrame) -> bool {
        let head = self.head.load(Ordering::Relaxed);
        let tail = self.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) >= self.slots.len() {
            return false;
        }
        let slot = &self.slots[head % self.slots.len()];
        // SAFETY: only the producer writes, and the consumer does not read slot `head` until the
        // release store below publishes it.
        unsafe { *slot.get() = *f };
        self.head.store(head.wrapping_add(1), Ordering::Release);
        true
    }

    fn pop(&self) -> Option<CanFrame> {
        let tail = self.tail.load(Ordering::Relaxed);
        let head = self.head.load(Ordering::Acquire);
        if tail == head {
            return None;
        }
        let slot = &self.slots[tail % self.slots.len()];
        // SAFETY: slot `tail` was published by the producer's release store of `head` (acquired
        // above) and is not rewritten until our release store of `tail` below frees it.
        let f = unsafe { *slot.get() };
        self.tail.store(tail.wrapping_add(1), Ordering::Release);
        Some(f)
    }
}

struct MemoryBusInner {
    name: String,
    endpoints: usize,
    /// `rings[from * endpoints + to]`.
    rings: Box<[Ring]>,
    claimed: AtomicUsize,
    /// Set by [`MemoryBus::set_bus_off`] (tests of the bus-off path).
    bus_off: AtomicBool,
}

/// An in-process CAN bus: every endpoint receives the frames the others send (never its own).
///
/// A stand-in for unit tests and in-process simulation, not a CAN medium: no arbitration, no
/// bit timing; frames from different senders may be received in any interleaving, frames of one
/// sender in order. Lock-free (one SPSC ring per ordered pair of endpoints, allocated by
/// [`MemoryBus::new`]), so endpoints may live on different threads. A send to a full ring fails
/// with [`TransportError::BufferFull`] as a saturated CAN controller would; the frame still
/// reaches the other endpoints.
#[derive(Clone)]
pub struct MemoryBus {
    inner: Arc<MemoryBusInner>,
}

impl core::fmt::Debug for MemoryBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("MemoryBus")
            .field("name", &self.inner.name)
            .field("endpoints", &self.inner.endpoints)
            .field("claimed", &self.inner.claimed.load(Ordering::Relaxed))
            .finish()
    }
}

/// All endpoints of a [`MemoryBus`] are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the memory bus has no free endpoint (capacity {0})")]
pub struct NoFreeEndpoint(pub usize);

impl MemoryBus {
    /// A bus named `mem` with [`MEMORY_BUS_ENDPOINTS`] endpoints of [`MEMORY_BUS_DEPTH`] frames.
    pub fn new() -> Self {
        Self::with_capacity("mem", MEMORY_BUS_ENDPOINTS, MEMORY_BUS_DEPTH)
    }

    /// A bus with `endpoints` endpoints, each holding `depth` frames from each other endpoint.
    pub fn with_capacity(name: &str, endpoints: usize, depth: usize) -> Self {
        let depth = depth.max(1);
        let rings = (0..endpoints * endpoints)
            .map(|_| Ring::new(depth))
            .collect();
        MemoryBus {
            inner: Arc::new(MemoryBusInner {
                name: name.to_owned(),
                endpoints,
                rings,
                claimed: AtomicUsize::new(0),
                bus_off: AtomicBool::new(false),
            }),
        }
    }

    /// A new endpoint. It receives only frames sent after it was created.
    ///
    /// # Panics
    /// When all endpoints are taken (a programming error: size the bus with
    /// [`MemoryBus::with_capacity`]); [`MemoryBus::try_endpoint`] reports it instead.
    pub fn endpoint(&self) -> MemoryEndpoint {
        match self.try_endpoint() {
            Ok(e) => e,
            Err(e) => panic!("{e}"),
        }
    }

    /// A new endpoint, or an error when all are taken.
    pub fn try_endpoint(&self) -> Result<MemoryEndpoint, NoFreeEndpoint> {
        let index = self.inner.claimed.fetch_add(1, Ordering::AcqRel);
        if index >= self.inner.endpoints {
            self.inner.claimed.fetch_sub(1, Ordering::AcqRel);
            return Err(NoFreeEndpoint(self.inner.endpoints));
        }
        Ok(MemoryEndpoint {
            bus: Arc::clone(&self.inner),
            index,
            next_rx: 0,
        })
    }

    /// Simulates a controller in bus-off (every send and receive fails with
    /// [`TransportError::BusOff`]) until cleared.
    pub fn set_bus_off(&self, off: bool) {
        self.inner.bus_off.store(off, Ordering::Release);
    }
}

impl Default for MemoryBus {
    fn default() -> Self {
        Self::new()
    }
}

/// One endpoint of a [`MemoryBus`]; `Send`, not `Clone` (it owns its ring ends).
pub struct MemoryEndpoint {
    bus: Arc<MemoryBusInner>,
    index: usize,
    /// Round-robin start among the senders, so that a chatty sender cannot starve the others.
    next_rx: usize,
}

impl core::fmt::Debug for MemoryEndpoint {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "MemoryEndpoint({}#{})", self.bus.name, self.index)
    }
}

impl CanTransport for MemoryEndpoint {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        if self.bus.bus_off.load(Ordering::Acquire) {
            return Err(TransportError::BusOff);
        }
        if frame.len as usize > CAN_MAX_DATA || (!frame.fd && frame.len > 8) {
            return Err(TransportError::Malformed);
        }
        let n = self.bus.endpoints;
        let claimed = self.bus.claimed.load(Ordering::Acquire).min(n);
        let mut full = false;
        for to in 0..claimed {
            if to != self.index && !self.bus.rings[self.index * n + to].push(frame) {
                full = true;
            }
        }
        if full {
            Err(TransportError::BufferFull)
        } else {
            Ok(())
        }
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        if self.bus.bus_off.load(Ordering::Acquire) {
            return Err(TransportError::BusOff);
        }
        let n = self.bus.endpoints;
        for k in 0..n {
            let from = (self.next_rx + k) % n;
            if from == self.index {
                continue;
            }
            if let Some(f) = self.bus.rings[from * n + self.index].pop() {
                self.next_rx = (from + 1) % n;
                return Ok(Some(f));
            }
        }
        Ok(None)
    }

    fn name(&self) -> &str {
        &self.bus.name
    }
}

// ------------------------------------------------------------------------------------------------
// SocketCAN
// ------------------------------------------------------------------------------------------------

/// Why a transport could not be opened (construction time, so it may carry text).
///
/// The messages leave the cause out: it is the error's `source()`, and every caller prints the
/// chain (anyhow's `{:#}`, the binaries' `chain()` loops), which would print it twice.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The SocketCAN interface could not be opened or configured.
    #[error("cannot open CAN interface `{interface}`")]
    SocketCan {
        /// Interface name.
        interface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The shared-memory stand-in could not be set up.
    #[error("cannot open the shared-memory CAN stand-in `{bus}`")]
    Shm {
        /// Bus name.
        bus: String,
        /// The iceoryx2 error.
        source: ipc_schema::ports::IpcError,
    },
}

/// A SocketCAN raw socket on one interface (`can0`, `vcan0`, ...), non-blocking.
///
/// Opened in FD mode when `fd` is set (then classical and FD frames both go through; the
/// interface's MTU must be 72, which `rodyman hil` sets for FD buses of the map). Error frames are
/// enabled so that bus-off surfaces as [`TransportError::BusOff`] from `recv`.
pub struct SocketCanTransport {
    socket: CanFdSocket,
    interface: String,
    fd: bool,
}

impl core::fmt::Debug for SocketCanTransport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "SocketCanTransport({}{})",
            self.interface,
            if self.fd { ", FD" } else { "" }
        )
    }
}

impl SocketCanTransport {
    /// Opens `interface`; `fd` enables CAN FD frames.
    pub fn open(interface: &str, fd: bool) -> Result<Self, OpenError> {
        let err = |source| OpenError::SocketCan {
            interface: interface.to_owned(),
            source,
        };
        // Always an FD-mode socket: it reads classical frames too, and on a classical bus `send`
        // refuses FD frames before the kernel sees them (the kernel would refuse them at MTU 16).
        let socket = CanFdSocket::open(interface).map_err(err)?;
        socket.set_nonblocking(true).map_err(err)?;
        socket
            .set_error_filter(libc::CAN_ERR_BUSOFF | libc::CAN_ERR_RESTARTED)
            .map_err(err)?;
        Ok(SocketCanTransport {
            socket,
            interface: interface.to_owned(),
            fd,
        })
    }

    /// The socket's file descriptor, for `poll(2)` in non-RT pollers (the drive emulator).
    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        use std::os::fd::AsRawFd;
        self.socket.as_raw_fd()
    }
}

fn io_error(e: &std::io::Error) -> TransportError {
    match e.raw_os_error() {
        Some(libc::EAGAIN) | Some(libc::ENOBUFS) => TransportError::BufferFull,
        Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO) => TransportError::BusOff,
        Some(code) => TransportError::Io(code),
        None if e.kind() == std::io::ErrorKind::WouldBlock => TransportError::BufferFull,
        None => TransportError::Io(0),
    }
}

/// Foreign frames a [`SocketCanTransport::recv`] skips before it returns `None` for this poll.
pub const MAX_SKIPPED_PER_RECV: usize = 32;

/// What a frame read from a CAN socket is to the master.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Received {
    /// An 11-bit data frame (classical or FD): ours to decode.
    Frame(CanFrame),
    /// The controller reported bus-off.
    BusOff,
    /// Anything else on the wire: 29-bit traffic of another protocol, remote frames (CANopen
    /// uses none here), error reports that carry no frame ("restarted", warnings).
    Foreign,
}

fn classify(any: &CanAnyFrame) -> Received {
    let (id_word, data, fd) = match any {
        CanAnyFrame::Normal(f) => (f.id_word(), f.data(), false),
        CanAnyFrame::Fd(f) => (f.id_word(), f.data(), true),
        CanAnyFrame::Error(f) => {
            return if f.error_bits() & libc::CAN_ERR_BUSOFF != 0 {
                Received::BusOff
            } else {
                Received::Foreign
            };
        }
        CanAnyFrame::Remote(_) => return Received::Foreign,
    };
    if id_word & libc::CAN_EFF_FLAG != 0 {
        return Received::Foreign;
    }
    let mut out = CanFrame::EMPTY;
    out.id = id_word & libc::CAN_SFF_MASK;
    let n = data.len().min(CAN_MAX_DATA);
    out.data[..n].copy_from_slice(&data[..n]);
    out.len = n as u8;
    out.fd = fd;
    Received::Frame(out)
}

impl CanTransport for SocketCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let id = StandardId::new(frame.id as u16)
            .filter(|_| frame.id <= 0x7FF)
            .ok_or(TransportError::Malformed)?;
        let len = frame.len as usize;
        let result = if frame.fd {
            if !self.fd {
                return Err(TransportError::FdNotEnabled);
            }
            if len > CAN_MAX_DATA {
                return Err(TransportError::Malformed);
            }
            let padded = fd_padded_len(len);
            let f = CanFdFrame::with_flags(id, &frame.data[..padded], FdFlags::BRS)
                .ok_or(TransportError::Malformed)?;
            self.socket.write_frame(&f)
        } else {
            if len > 8 {
                return Err(TransportError::Malformed);
            }
            let f = CanDataFrame::new(id, &frame.data[..len]).ok_or(TransportError::Malformed)?;
            self.socket.write_frame(&f)
        };
        result.map_err(|e| io_error(&e))
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        // Bounded: a babbling foreign node (29-bit or remote frames, error reports) must not
        // keep the 1 kHz thread reading; what is left waits for the next cycle's poll.
        for _ in 0..MAX_SKIPPED_PER_RECV {
            let any = match self.socket.read_frame() {
                Ok(f) => f,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) => return Err(io_error(&e)),
            };
            match classify(&any) {
                Received::Frame(f) => return Ok(Some(f)),
                Received::BusOff => return Err(TransportError::BusOff),
                Received::Foreign => {}
            }
        }
        Ok(None)
    }

    fn name(&self) -> &str {
        &self.interface
    }
}

// ------------------------------------------------------------------------------------------------
// ShmBus
// ------------------------------------------------------------------------------------------------

/// A cross-process CAN stand-in over iceoryx2 shared memory, for kernels without CAN: one
/// publish-subscribe service `rodyman/canbus/<bus>` ([`ipc_schema::ports::can_bus_service`]) per
/// bus, payload [`ipc_schema::CanFrameMsg`] tagged with this endpoint's sender id so that it skips
/// its own frames.
///
/// Not CAN: no arbitration, no bit timing, no error frames; each subscriber buffers
/// `CanFrameMsg::QOS.subscriber_buffer_size` frames and overwrites the oldest beyond that
/// (safe overflow). The node and both ports are created in [`ShmBus::open`]; later endpoints are
/// discovered by iceoryx2 when ports are updated, so open every endpoint before the loop starts.
/// iceoryx2's `ipc` ports are not `Send`: open the bus on the thread that uses it.
pub struct ShmBus {
    // Field order: ports before the node they belong to.
    publisher: ipc_schema::ports::Publisher<ipc_schema::CanFrameMsg>,
    subscriber: ipc_schema::ports::Subscriber<ipc_schema::CanFrameMsg>,
    _node: ipc_schema::ports::IpcNode,
    bus: String,
    sender: u32,
}

impl core::fmt::Debug for ShmBus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "ShmBus(stand-in {}, sender {:#x})",
            self.bus, self.sender
        )
    }
}

static SHM_ENDPOINTS: AtomicUsize = AtomicUsize::new(0);

impl ShmBus {
    /// Opens (or creates) the stand-in bus `bus`; `role` names the iceoryx2 node (e.g.
    /// `rt_control`, `drives`).
    pub fn open(bus: &str, role: &str) -> Result<Self, OpenError> {
        let err = |source| OpenError::Shm {
            bus: bus.to_owned(),
            source,
        };
        let n = SHM_ENDPOINTS.fetch_add(1, Ordering::Relaxed) as u32;
        // Unique among live endpoints: pid in the high bits, a per-process counter in the low 8.
        let sender = (std::process::id() << 8) | (n & 0xFF);
        let node = ipc_schema::ports::open_node(&format!("{role}-can-{bus}")).map_err(err)?;
        let service = ipc_schema::ports::can_bus_service(bus);
        let publisher = ipc_schema::ports::publisher::<ipc_schema::CanFrameMsg>(&node, &service)
            .map_err(err)?;
        let subscriber = ipc_schema::ports::subscriber::<ipc_schema::CanFrameMsg>(&node, &service)
            .map_err(err)?;
        Ok(ShmBus {
            publisher,
            subscriber,
            _node: node,
            bus: bus.to_owned(),
            sender,
        })
    }

    /// This endpoint's sender id.
    pub fn sender_id(&self) -> u32 {
        self.sender
    }
}

impl CanTransport for ShmBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        if frame.len as usize > CAN_MAX_DATA || (!frame.fd && frame.len > 8) || frame.id > 0x7FF {
            return Err(TransportError::Malformed);
        }
        let msg = ipc_schema::CanFrameMsg {
            sender: self.sender,
            id: frame.id,
            extended: 0,
            fd: frame.fd as u8,
            len: frame.len,
            reserved: 0,
            data: frame.data,
            timestamp_ns: ipc_schema::monotonic_ns(),
        };
        self.publisher
            .send_copy(msg)
            .map(|_| ())
            .map_err(|_| TransportError::Ipc)
    }

    fn recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        loop {
            let Some(sample) = self.subscriber.receive().map_err(|_| TransportError::Ipc)? else {
                return Ok(None);
            };
            let m = *sample.payload();
            if m.sender == self.sender {
                continue;
            }
            if m.extended != 0 || m.id > 0x7FF || m.len as usize > CAN_MAX_DATA {
                // Written by something that is not a RoDyMan endpoint: not a frame of ours.
                continue;
            }
            return Ok(Some(CanFrame {
                id: m.id,
                len: m.len,
                data: m.data,
                fd: m.fd != 0,
            }));
        }
    }

    fn name(&self) -> &str {
        &self.bus
    }
}

// ------------------------------------------------------------------------------------------------
// AnyTransport
// ------------------------------------------------------------------------------------------------

/// One of the transports, so that the loop holds a `Vec<AnyTransport>` (one per bus).
#[derive(Debug)]
pub enum AnyTransport {
    /// A SocketCAN interface.
    SocketCan(SocketCanTransport),
    /// The cross-process shared-memory stand-in.
    Shm(ShmBus),
    /// The in-process stand-in.
    Memory(MemoryEndpoint),
}

impl CanTransport for AnyTransport {
    #[inline]
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        match self {
            AnyTransport::SocketCan(t) => t.send(frame),
            AnyTransport::Shm(t) => t.send(frame),
            AnyTransport::Memory(t) => t.send(frame),
        }
    }
    #[inline]
    fn recv(&mut self) -> Result<Option<CanFrame>, TransportError> {
        match self {
            AnyTransport::SocketCan(t) => t.recv(),
            AnyTransport::Shm(t) => t.recv(),
            AnyTransport::Memory(t) => t.recv(),
        }
    }
    fn name(&self) -> &str {
        match self {
            AnyTransport::SocketCan(t) => t.name(),
            AnyTransport::Shm(t) => t.name(),
            AnyTransport::Memory(t) => t.name(),
        }
    }
}

/// Which medium to open the map's buses on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransportKind {
    /// SocketCAN interfaces named by the map (`can0`, `vcan0`, ...).
    SocketCan,
    /// The shared-memory stand-in (`rodyman/canbus/<bus name>`).
    Shm,
}

impl TransportKind {
    /// Every kind, in the order error messages list them: the one list parsing and messages are
    /// derived from, so that a new kind cannot be accepted without being named (or the reverse).
    pub const ALL: [TransportKind; 2] = [TransportKind::SocketCan, TransportKind::Shm];

    /// The name a command line gives it.
    pub const fn name(self) -> &'static str {
        match self {
            TransportKind::SocketCan => "socketcan",
            TransportKind::Shm => "shm",
        }
    }
}

/// `names` as a message lists alternatives: `a`, `a or b`, `a, b or c`.
pub fn alternatives<'a>(names: impl IntoIterator<Item = &'a str>) -> String {
    let names: Vec<&str> = names.into_iter().collect();
    match names.split_last() {
        None => String::new(),
        Some((last, [])) => (*last).to_owned(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

impl core::str::FromStr for TransportKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        TransportKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown transport `{s}` (expected {})",
                    alternatives(TransportKind::ALL.map(TransportKind::name))
                )
            })
    }
}

impl AnyTransport {
    /// Opens bus `bus` (interface `interface`, FD when `fd`) on `kind`; `role` names the
    /// iceoryx2 node for the stand-in.
    pub fn open(
        kind: TransportKind,
        bus: &str,
        interface: &str,
        fd: bool,
        role: &str,
    ) -> Result<Self, OpenError> {
        Ok(match kind {
            TransportKind::SocketCan => {
                AnyTransport::SocketCan(SocketCanTransport::open(interface, fd)?)
            }
            TransportKind::Shm => AnyTransport::Shm(ShmBus::open(bus, role)?),
        })
    }

    /// Opens every bus of `map` on `kind`, in the map's order (what [`super::DriveSet::new`]
    /// takes); the error names the interface or bus that failed.
    pub fn open_map(
        kind: TransportKind,
        map: &hw_config::map::HardwareMap,
        role: &str,
    ) -> Result<Vec<Self>, OpenError> {
        map.buses
            .iter()
            .map(|b| AnyTransport::open(kind, &b.name, &b.interface, b.fd, role))
            .collect()
    }

    /// The socket's fd for `poll(2)`, `None` for the stand-ins.
    pub fn raw_fd(&self) -> Option<std::os::fd::RawFd> {
        match self {
            AnyTransport::SocketCan(t) => Some(t.raw_fd()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u32, b: u8) -> CanFrame {
        CanFrame::new(id, &[b; 8], false).unwrap()
    }

    #[test]
    fn socket_frames_are_ours_only_when_11_bit_data_and_bus_off_is_told_apart() {
        use socketcan::{CanErrorFrame, CanRemoteFrame, ExtendedId};
        let data = CanDataFrame::new(StandardId::new(0x181).unwrap(), &[1, 2, 3]).unwrap();
        match classify(&CanAnyFrame::Normal(data)) {
            Received::Frame(f) => {
                assert_eq!((f.id, f.len, f.fd), (0x181, 3, false));
                assert_eq!(&f.data[..3], &[1, 2, 3]);
            }
            other => panic!("an 11-bit data frame is ours: {other:?}"),
        }
        let fd = CanFdFrame::new(StandardId::new(0x201).unwrap(), &[7; 12]).unwrap();
        assert!(matches!(
            classify(&CanAnyFrame::Fd(fd)),
            Received::Frame(f) if f.fd && f.id == 0x201 && f.len == 12
        ));
        let extended = CanDataFrame::new(ExtendedId::new(0x181).unwrap(), &[0; 8]).unwrap();
        assert_eq!(classify(&CanAnyFrame::Normal(extended)), Received::Foreign);
        let remote = CanRemoteFrame::new_remote(StandardId::new(0x181).unwrap(), 8).unwrap();
        assert_eq!(classify(&CanAnyFrame::Remote(remote)), Received::Foreign);
        let bus_off = CanErrorFrame::new_error(libc::CAN_ERR_BUSOFF, &[0; 8]).unwrap();
        assert_eq!(classify(&CanAnyFrame::Error(bus_off)), Received::BusOff);
        let restarted = CanErrorFrame::new_error(libc::CAN_ERR_RESTARTED, &[0; 8]).unwrap();
        assert_eq!(classify(&CanAnyFrame::Error(restarted)), Received::Foreign);
    }

    #[test]
    fn every_memory_endpoint_sees_the_others_frames_but_not_its_own() {
        let bus = MemoryBus::new();
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        let mut c = bus.endpoint();
        a.send(&frame(0x181, 1)).unwrap();
        assert_eq!(a.recv().unwrap(), None);
        assert_eq!(b.recv().unwrap(), Some(frame(0x181, 1)));
        assert_eq!(c.recv().unwrap(), Some(frame(0x181, 1)));
        assert_eq!(b.recv().unwrap(), None);
    }

    #[test]
    fn one_senders_frames_arrive_in_order() {
        let bus = MemoryBus::new();
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        for i in 0..100u8 {
            a.send(&frame(0x200 + i as u32, i)).unwrap();
        }
        for i in 0..100u8 {
            assert_eq!(b.recv().unwrap().unwrap().data[0], i);
        }
    }

    #[test]
    fn a_full_ring_reports_buffer_full_and_keeps_the_old_frames() {
        let bus = MemoryBus::with_capacity("t", 2, 4);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        for i in 0..4 {
            a.send(&frame(0x100 + i, 0)).unwrap();
        }
        assert_eq!(a.send(&frame(0x1FF, 0)), Err(TransportError::BufferFull));
        assert_eq!(b.recv().unwrap().unwrap().id, 0x100);
        a.send(&frame(0x1FF, 0)).unwrap();
    }

    #[test]
    fn a_bus_without_free_endpoints_says_so() {
        let bus = MemoryBus::with_capacity("t", 1, 4);
        let _a = bus.endpoint();
        assert_eq!(bus.try_endpoint().err(), Some(NoFreeEndpoint(1)));
    }

    #[test]
    fn bus_off_is_reported_on_send_and_receive_until_cleared() {
        let bus = MemoryBus::new();
        let mut a = bus.endpoint();
        bus.set_bus_off(true);
        assert_eq!(a.send(&frame(1, 0)), Err(TransportError::BusOff));
        assert_eq!(a.recv(), Err(TransportError::BusOff));
        bus.set_bus_off(false);
        assert_eq!(a.recv(), Ok(None));
    }

    #[test]
    fn a_classical_frame_longer_than_eight_bytes_is_refused_as_malformed() {
        let bus = MemoryBus::new();
        let mut a = bus.endpoint();
        let mut f = frame(1, 0);
        f.len = 12;
        assert_eq!(a.send(&f), Err(TransportError::Malformed));
    }

    #[test]
    fn memory_endpoints_carry_frames_between_threads() {
        let bus = MemoryBus::with_capacity("t", 2, 64);
        let mut tx = bus.endpoint();
        let mut rx = bus.endpoint();
        let n = 10_000u32;
        let producer = std::thread::spawn(move || {
            let mut i = 0;
            while i < n {
                let f = CanFrame::new(i % 0x800, &i.to_le_bytes(), false).unwrap();
                match tx.send(&f) {
                    Ok(()) => i += 1,
                    Err(TransportError::BufferFull) => std::thread::yield_now(),
                    Err(e) => panic!("{e}"),
                }
            }
        });
        let mut next = 0u32;
        while next < n {
            match rx.recv().unwrap() {
                Some(f) => {
                    assert_eq!(
                        u32::from_le_bytes([f.data[0], f.data[1], f.data[2], f.data[3]]),
                        next
                    );
                    next += 1;
                }
                None => std::thread::yield_now(),
            }
        }
        producer.join().unwrap();
    }

    #[test]
    fn a_missing_socketcan_interface_is_an_open_error_naming_it() {
        let e = SocketCanTransport::open("rdm_no_such0", false).unwrap_err();
        assert!(e.to_string().contains("rdm_no_such0"), "{e}");
    }

    #[test]
    fn a_missing_socketcan_interface_prints_its_cause_once_in_the_error_chain() {
        use std::error::Error as _;
        let e = SocketCanTransport::open("rdm_no_such0", false).unwrap_err();
        let cause = e.source().expect("the OS error is the source").to_string();
        assert!(!cause.is_empty());
        // As the binaries print it: the error, then each source after `: `.
        let line = format!("{:#}", anyhow::Error::from(e));
        assert_eq!(
            line.matches(cause.as_str()).count(),
            1,
            "the cause is not printed exactly once: {line}"
        );
        assert_eq!(
            line,
            format!("cannot open CAN interface `rdm_no_such0`: {cause}")
        );
    }

    #[test]
    fn an_unknown_transport_name_is_refused_naming_every_transport() {
        let e = "carrier-pigeon".parse::<TransportKind>().unwrap_err();
        assert_eq!(
            e,
            "unknown transport `carrier-pigeon` (expected socketcan or shm)"
        );
        assert_eq!("shm".parse::<TransportKind>(), Ok(TransportKind::Shm));
        assert_eq!(
            "socketcan".parse::<TransportKind>(),
            Ok(TransportKind::SocketCan)
        );
        // Every listed name parses back to its kind.
        for k in TransportKind::ALL {
            assert_eq!(k.name().parse::<TransportKind>(), Ok(k));
        }
    }

    #[test]
    fn alternatives_are_listed_with_commas_and_a_final_or() {
        assert_eq!(alternatives([]), "");
        assert_eq!(alternatives(["a"]), "a");
        assert_eq!(alternatives(["a", "b"]), "a or b");
        assert_eq!(alternatives(["a", "b", "c"]), "a, b or c");
    }
}
