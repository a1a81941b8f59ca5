//! The live SocketCAN source: a CAN FD raw socket read by a blocking loop on a
//! std thread, frames sent to a channel with their kernel receive time. The
//! async wiring (a tokio task draining the channel) is the caller's.

use super::frame::CanFrame;
use socketcan::{CanAnyFrame, CanFdSocket, EmbeddedFrame, Frame, Socket, SocketOptions};
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::Arc;
use std::time::{Duration, UNIX_EPOCH};

#[derive(Debug, thiserror::Error)]
pub enum SocketError {
    #[error(
        "the kernel has no CAN support (AF_CAN): load can/can-raw modules or use source kind mcap/candump ({0})"
    )]
    NoCanSupport(#[source] io::Error),
    #[error("no CAN interface {iface:?} ({source}); see `ip link` (a virtual one: `ip link add {iface} type vcan`)")]
    NoSuchInterface {
        iface: String,
        #[source]
        source: io::Error,
    },
    #[error("opening CAN interface {iface:?}: {source}")]
    Open {
        iface: String,
        #[source]
        source: io::Error,
    },
    #[error("reading CAN interface {iface:?}: {source}")]
    Read {
        iface: String,
        #[source]
        source: io::Error,
    },
    #[error("writing CAN interface {iface:?}: {source}")]
    Write {
        iface: String,
        #[source]
        source: io::Error,
    },
}

/// Sorts an error of `socket(AF_CAN, ...)`/`bind` into what an operator can act on.
pub fn classify_open_error(iface: &str, e: io::Error) -> SocketError {
    match e.raw_os_error() {
        // No AF_CAN family (can.ko absent) or no CAN_RAW protocol (can-raw.ko absent).
        Some(code) if code == EAFNOSUPPORT || code == EPROTONOSUPPORT => {
            SocketError::NoCanSupport(e)
        }
        Some(code) if code == ENODEV || code == ENXIO => SocketError::NoSuchInterface {
            iface: iface.to_string(),
            source: e,
        },
        _ => SocketError::Open {
            iface: iface.to_string(),
            source: e,
        },
    }
}

// Linux errno values; socketcan re-exports no errno names.
const EAFNOSUPPORT: i32 = 97;
const EPROTONOSUPPORT: i32 = 93;
const ENODEV: i32 = 19;
const ENXIO: i32 = 6;

/// One received frame and its kernel receive time (ns since the epoch).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Received {
    pub rx_ns: u64,
    pub frame: CanFrame,
}

pub struct CanSource {
    sock: CanFdSocket,
    iface: String,
}

impl CanSource {
    /// Opens `iface` for CAN FD with kernel receive timestamps.
    pub fn open(iface: &str) -> Result<CanSource, SocketError> {
        // Probing the family first (interface index 0 = any CAN interface)
        // separates "no CAN in this kernel" from "no such interface": the
        // name lookup alone would report ENODEV for both.
        drop(CanFdSocket::open_iface(0).map_err(|e| classify_open_error(iface, e))?);
        let sock = CanFdSocket::open(iface).map_err(|e| classify_open_error(iface, e))?;
        sock.set_recv_timestamp(true)
            .map_err(|e| classify_open_error(iface, e))?;
        Ok(CanSource {
            sock,
            iface: iface.to_string(),
        })
    }

    /// Next data frame, or `None` after `timeout` without one. Remote and
    /// error frames are skipped (bus errors show up as missing data frames).
    pub fn recv(&self, timeout: Duration) -> Result<Option<Received>, SocketError> {
        self.sock
            .set_read_timeout(timeout)
            .map_err(|e| self.read_err(e))?;
        loop {
            let (any, t) = match self.sock.read_frame_with_timestamp() {
                Ok(v) => v,
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    return Ok(None)
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.read_err(e)),
            };
            let rx_ns = t
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(0);
            if let Some(frame) = convert(&any) {
                return Ok(Some(Received { rx_ns, frame }));
            }
        }
    }

    /// Sends a frame (the host's SYNC frames).
    pub fn send(&self, frame: &CanFrame) -> Result<(), SocketError> {
        let werr = |source| SocketError::Write {
            iface: self.iface.clone(),
            source,
        };
        let id = to_id(frame).ok_or_else(|| werr(io::Error::from(io::ErrorKind::InvalidInput)))?;
        if frame.fd {
            let mut flags = socketcan::id::FdFlags::empty();
            flags.set(socketcan::id::FdFlags::BRS, frame.brs);
            flags.set(socketcan::id::FdFlags::ESI, frame.esi);
            let f = socketcan::CanFdFrame::with_flags(id, frame.data(), flags)
                .ok_or_else(|| werr(io::Error::from(io::ErrorKind::InvalidInput)))?;
            self.sock.write_frame(&f).map_err(werr)
        } else {
            let f = socketcan::CanDataFrame::new(id, frame.data())
                .ok_or_else(|| werr(io::Error::from(io::ErrorKind::InvalidInput)))?;
            self.sock.write_frame(&f).map_err(werr)
        }
    }

    fn read_err(&self, source: io::Error) -> SocketError {
        SocketError::Read {
            iface: self.iface.clone(),
            source,
        }
    }
}

fn to_id(f: &CanFrame) -> Option<socketcan::Id> {
    if f.extended {
        socketcan::ExtendedId::new(f.id).map(socketcan::Id::Extended)
    } else {
        socketcan::StandardId::new(f.id as u16).map(socketcan::Id::Standard)
    }
}

fn convert(any: &CanAnyFrame) -> Option<CanFrame> {
    match any {
        CanAnyFrame::Fd(f) => CanFrame::fd(
            f.raw_id(),
            f.is_extended(),
            f.is_brs(),
            f.is_esi(),
            f.data(),
        )
        .ok(),
        CanAnyFrame::Normal(f) => CanFrame::classic(f.raw_id(), f.is_extended(), f.data()).ok(),
        CanAnyFrame::Remote(_) | CanAnyFrame::Error(_) => None,
    }
}

/// Reads `source` on a new thread until `stop` is set or the receiver hangs up;
/// checks `stop` at least every 100 ms. Ends with the read error, if any.
pub fn spawn_reader(
    source: CanSource,
    tx: SyncSender<Received>,
    stop: Arc<AtomicBool>,
) -> io::Result<std::thread::JoinHandle<Result<(), SocketError>>> {
    std::thread::Builder::new()
        .name(format!("can-{}", source.iface))
        .spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                if let Some(r) = source.recv(Duration::from_millis(100))? {
                    if tx.send(r).is_err() {
                        break;
                    }
                }
            }
            Ok(())
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classifies_errno() {
        let k = |code| classify_open_error("can0", io::Error::from_raw_os_error(code));
        assert!(matches!(k(EAFNOSUPPORT), SocketError::NoCanSupport(_)));
        assert!(matches!(k(EPROTONOSUPPORT), SocketError::NoCanSupport(_)));
        assert!(matches!(k(ENODEV), SocketError::NoSuchInterface { .. }));
        assert!(matches!(k(13), SocketError::Open { .. }));
        let msg = k(EAFNOSUPPORT).to_string();
        assert!(msg.starts_with(
            "the kernel has no CAN support (AF_CAN): load can/can-raw modules or use source kind mcap/candump"
        ));
    }

    /// This machine's kernel has no AF_CAN; where one has it, opening a
    /// missing interface must say so instead.
    #[test]
    fn opening_vcan0_here_fails_clearly() {
        let has_af_can = CanFdSocket::open_iface(0).is_ok();
        match CanSource::open("vcan0") {
            Err(SocketError::NoCanSupport(e)) => {
                assert!(!has_af_can);
                assert_eq!(e.raw_os_error(), Some(EAFNOSUPPORT));
            }
            Err(SocketError::NoSuchInterface { .. }) => assert!(has_af_can),
            Ok(_) => assert!(has_af_can, "opened vcan0 without AF_CAN?"),
            Err(e) => panic!("unexpected error: {e}"),
        }
        // The assertion for this machine in particular (no CAN modules).
        if std::path::Path::new("/proc/net/can").exists() {
            return;
        }
        assert!(matches!(
            CanSource::open("vcan0"),
            Err(SocketError::NoCanSupport(_))
        ));
    }

    #[test]
    fn converts_socketcan_frames() {
        let id = socketcan::StandardId::new(0x083).unwrap();
        let f =
            socketcan::CanFdFrame::with_flags(id, &[7u8; 64], socketcan::id::FdFlags::BRS).unwrap();
        let c = convert(&CanAnyFrame::Fd(f)).unwrap();
        assert_eq!(
            (c.id, c.extended, c.fd, c.brs, c.esi),
            (0x083, false, true, true, false)
        );
        assert_eq!(c.data(), &[7u8; 64]);
        let n =
            socketcan::CanDataFrame::new(socketcan::ExtendedId::new(0x1234_5678).unwrap(), &[1, 2])
                .unwrap();
        let c = convert(&CanAnyFrame::Normal(n)).unwrap();
        assert_eq!((c.id, c.extended, c.fd), (0x1234_5678, true, false));
        assert_eq!(
            to_id(&c),
            Some(socketcan::Id::Extended(
                socketcan::ExtendedId::new(0x1234_5678).unwrap()
            ))
        );
    }
}
