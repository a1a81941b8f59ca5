//! Encode and decode of the sensor-node frames; the layout is documented in the
//! module root (`super`), which is the contract firmware implements.

use serde::Deserialize;

/// Bytes of every data frame (the largest CAN FD length).
pub const DATA_LEN: usize = 64;
/// Bytes before the samples in a data frame.
pub const DATA_HEADER_LEN: usize = 16;
/// Bytes available for samples in a data frame.
pub const PAYLOAD_LEN: usize = DATA_LEN - DATA_HEADER_LEN;
/// Bytes of an announce frame.
pub const ANNOUNCE_LEN: usize = 16;
/// Bytes of a sync frame.
pub const SYNC_LEN: usize = 8;
/// Bytes of an environmental frame.
pub const ENV_LEN: usize = 12;
/// Version byte that leads data and announce frames of this layout.
pub const LAYOUT_VERSION: u8 = 1;
/// Highest node id (7 bits); 0 is the host.
pub const MAX_NODE: u8 = 0x7F;
/// Most channels a node may carry in one frame.
pub const MAX_CHANNELS: u8 = 16;

/// Lengths a CAN FD frame can have on the wire (DLC 0..=15).
pub const FD_LENGTHS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// Message type, bits 10..7 of the 11-bit CAN id. Lower ids win arbitration,
/// so sync (time-critical, rare) beats data, and data beats announce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MsgType {
    Sync = 0,
    Data = 1,
    Announce = 2,
    /// Slow environmental readings (temperature, humidity, wind): last.
    Environment = 3,
}

/// Wire format of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleFormat {
    /// 16-bit little-endian two's complement.
    I16,
    /// 24-bit little-endian two's complement.
    #[default]
    I24,
}

impl SampleFormat {
    pub fn code(self) -> u8 {
        match self {
            SampleFormat::I16 => 1,
            SampleFormat::I24 => 2,
        }
    }

    pub fn from_code(code: u8) -> Option<SampleFormat> {
        match code {
            1 => Some(SampleFormat::I16),
            2 => Some(SampleFormat::I24),
            _ => None,
        }
    }

    pub fn bytes(self) -> usize {
        match self {
            SampleFormat::I16 => 2,
            SampleFormat::I24 => 3,
        }
    }

    /// Inclusive raw range.
    pub fn range(self) -> (i32, i32) {
        match self {
            SampleFormat::I16 => (i16::MIN as i32, i16::MAX as i32),
            SampleFormat::I24 => (-(1 << 23), (1 << 23) - 1),
        }
    }

    /// Most rows of `channels` channels that fit one data frame.
    pub fn max_rows(self, channels: u8) -> usize {
        PAYLOAD_LEN / (self.bytes() * channels.max(1) as usize)
    }
}

/// One raw CAN or CAN FD frame as it is on the bus or in a candump log.
#[derive(Clone, PartialEq, Eq)]
pub struct CanFrame {
    /// Identifier without flag bits (11 or 29 bits).
    pub id: u32,
    pub extended: bool,
    /// CAN FD frame (else classic CAN 2.0).
    pub fd: bool,
    /// CAN FD bit-rate switch.
    pub brs: bool,
    /// CAN FD error-state indicator.
    pub esi: bool,
    len: u8,
    buf: [u8; DATA_LEN],
}

impl std::fmt::Debug for CanFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CanFrame")
            .field("id", &format_args!("{:#x}", self.id))
            .field("extended", &self.extended)
            .field("fd", &self.fd)
            .field("brs", &self.brs)
            .field("esi", &self.esi)
            .field("data", &self.data())
            .finish()
    }
}

impl CanFrame {
    /// A CAN FD frame; `data.len()` must be one of [`FD_LENGTHS`].
    pub fn fd(
        id: u32,
        extended: bool,
        brs: bool,
        esi: bool,
        data: &[u8],
    ) -> Result<Self, FrameError> {
        if !FD_LENGTHS.contains(&data.len()) {
            return Err(FrameError::InvalidFdLength(data.len()));
        }
        Self::build(id, extended, true, brs, esi, data)
    }

    /// A classic CAN 2.0 data frame of at most 8 bytes.
    pub fn classic(id: u32, extended: bool, data: &[u8]) -> Result<Self, FrameError> {
        if data.len() > 8 {
            return Err(FrameError::ClassicTooLong(data.len()));
        }
        Self::build(id, extended, false, false, false, data)
    }

    fn build(
        id: u32,
        extended: bool,
        fd: bool,
        brs: bool,
        esi: bool,
        data: &[u8],
    ) -> Result<Self, FrameError> {
        let max = if extended { 0x1FFF_FFFF } else { 0x7FF };
        if id > max {
            return Err(FrameError::IdOutOfRange { id, extended });
        }
        let mut buf = [0u8; DATA_LEN];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            extended,
            fd,
            brs,
            esi,
            len: data.len() as u8,
            buf,
        })
    }

    pub fn data(&self) -> &[u8] {
        &self.buf[..self.len as usize]
    }
}

/// Everything that can be wrong with a frame of this layout.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    #[error("CAN FD frames carry 0..=8, 12, 16, 20, 24, 32, 48 or 64 bytes, not {0}")]
    InvalidFdLength(usize),
    #[error("a classic CAN frame carries at most 8 bytes, not {0}")]
    ClassicTooLong(usize),
    #[error("CAN id {id:#x} does not fit {} bits", if *extended { 29 } else { 11 })]
    IdOutOfRange { id: u32, extended: bool },
    #[error("CAN id {0:#x} is extended (29-bit); sensor nodes use 11-bit ids")]
    ExtendedId(u32),
    #[error("CAN id {id:#x}: unknown message type {msg_type}")]
    UnknownType { id: u32, msg_type: u8 },
    #[error("{what} frames must be CAN FD")]
    NotFd { what: &'static str },
    #[error("{what} frame of {got} bytes, the layout says {expected}")]
    WrongLength {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("layout version {0}, this decoder knows version {LAYOUT_VERSION}")]
    BadVersion(u8),
    #[error("unknown sample format code {0}")]
    BadFormat(u8),
    #[error("channel count {0} (1..={MAX_CHANNELS})")]
    BadChannelCount(u8),
    #[error("channel offset {offset} + count {count} exceeds {MAX_CHANNELS}")]
    BadChannelOffset { offset: u8, count: u8 },
    #[error("{rows} rows x {channels} channels x {bytes} bytes do not fit the {PAYLOAD_LEN}-byte payload (or rows is 0)")]
    BadRows {
        rows: u8,
        channels: u8,
        bytes: usize,
    },
    #[error("reserved byte {index} is {value:#04x}, must be 0")]
    NonZeroReserved { index: usize, value: u8 },
    #[error("padding byte {index} after the samples is {value:#04x}, must be 0")]
    NonZeroPadding { index: usize, value: u8 },
    #[error("node id {0} is not a sensor node (1..={MAX_NODE})")]
    BadNode(u8),
    #[error("sync frames come from node 0 (the host), not node {0}")]
    SyncFromNode(u8),
    #[error("announce: sample rate {0} Hz")]
    BadRate(u32),
    #[error("announce: scale {0} is not a positive finite number")]
    BadScale(f32),
    #[error("sample {value} out of the {format:?} range")]
    SampleOutOfRange { value: i32, format: SampleFormat },
    #[error("{samples} samples for {rows} rows x {channels} channels")]
    SampleCount {
        samples: usize,
        rows: u8,
        channels: u8,
    },
}

/// The 11-bit id of a message type from a node.
pub fn can_id(msg: MsgType, node: u8) -> u32 {
    ((msg as u32) << 7) | (node as u32 & 0x7F)
}

/// Splits an 11-bit id into message type and node.
pub fn split_id(id: u32, extended: bool) -> Result<(MsgType, u8), FrameError> {
    if extended {
        return Err(FrameError::ExtendedId(id));
    }
    if id > 0x7FF {
        return Err(FrameError::IdOutOfRange { id, extended });
    }
    let node = (id & 0x7F) as u8;
    let msg = match (id >> 7) as u8 {
        0 => MsgType::Sync,
        1 => MsgType::Data,
        2 => MsgType::Announce,
        3 => MsgType::Environment,
        t => return Err(FrameError::UnknownType { id, msg_type: t }),
    };
    Ok((msg, node))
}

/// A block of samples from one node: `rows` rows of `channel_count` channels,
/// starting at channel `channel_offset` of the node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataFrame {
    pub node: u8,
    pub seq: u16,
    /// Node clock at the first row's sample, ns.
    pub node_time_ns: u64,
    pub format: SampleFormat,
    pub channel_offset: u8,
    pub channel_count: u8,
    pub rows: u8,
    /// Row-major raw samples: `samples[k * channel_count + j]`.
    pub samples: Vec<i32>,
}

/// Sent by a node at boot and every few seconds; tells what it thinks it is.
#[derive(Debug, Clone, PartialEq)]
pub struct AnnounceFrame {
    pub node: u8,
    pub format: SampleFormat,
    /// Channels the node has in total.
    pub channels: u8,
    /// Rows the node puts in a full data frame.
    pub rows: u8,
    pub sample_rate_hz: u32,
    /// m/s^2 per LSB.
    pub scale: f32,
    /// Incremented by the node at every boot: a change means it restarted.
    pub boot_count: u32,
}

/// Host time broadcast by the host; nodes discipline their sample clocks to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncFrame {
    /// Host time (ns since the Unix epoch) at the frame's start of transmission.
    pub host_time_ns: u64,
}

/// Any frame of the layout.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Sync(SyncFrame),
    Data(DataFrame),
    Announce(AnnounceFrame),
    Environment(EnvFrame),
}

/// One environmental reading of a node (layout in the module root):
/// temperature in 0.01 degC, humidity in 0.1 %, wind in 0.01 m/s, the last
/// two optional.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EnvFrame {
    pub node: u8,
    /// The node's sensor index (a node may carry several sensors).
    pub sensor: u8,
    pub temperature_centi_c: i16,
    pub humidity_permille: Option<u16>,
    pub wind_cm_s: Option<u16>,
}

impl EnvFrame {
    const HUMIDITY: u8 = 1;
    const WIND: u8 = 2;

    pub fn encode(&self) -> Result<CanFrame, FrameError> {
        if self.node == 0 || self.node > MAX_NODE {
            return Err(FrameError::BadNode(self.node));
        }
        let mut b = [0u8; ENV_LEN];
        b[0] = LAYOUT_VERSION;
        b[1] = self.sensor;
        b[2] = self.humidity_permille.map_or(0, |_| Self::HUMIDITY)
            | self.wind_cm_s.map_or(0, |_| Self::WIND);
        b[4..6].copy_from_slice(&self.temperature_centi_c.to_le_bytes());
        b[6..8].copy_from_slice(&self.humidity_permille.unwrap_or(0).to_le_bytes());
        b[8..10].copy_from_slice(&self.wind_cm_s.unwrap_or(0).to_le_bytes());
        CanFrame::fd(
            can_id(MsgType::Environment, self.node),
            false,
            true,
            false,
            &b,
        )
    }

    pub fn decode(node: u8, data: &[u8]) -> Result<EnvFrame, FrameError> {
        if node == 0 {
            return Err(FrameError::BadNode(node));
        }
        if data.len() != ENV_LEN {
            return Err(FrameError::WrongLength {
                what: "environment",
                expected: ENV_LEN,
                got: data.len(),
            });
        }
        if data[0] != LAYOUT_VERSION {
            return Err(FrameError::BadVersion(data[0]));
        }
        for index in [3, 10, 11] {
            if data[index] != 0 {
                return Err(FrameError::NonZeroReserved {
                    index,
                    value: data[index],
                });
            }
        }
        if data[2] & !(Self::HUMIDITY | Self::WIND) != 0 {
            return Err(FrameError::NonZeroReserved {
                index: 2,
                value: data[2],
            });
        }
        let u16_at = |i: usize| u16::from_le_bytes([data[i], data[i + 1]]);
        // An absent value's bytes are 0, so that a frame has one encoding.
        for (flag, index) in [(Self::HUMIDITY, 6), (Self::WIND, 8)] {
            if data[2] & flag == 0 && u16_at(index) != 0 {
                return Err(FrameError::NonZeroReserved {
                    index,
                    value: data[index] | data[index + 1],
                });
            }
        }
        Ok(EnvFrame {
            node,
            sensor: data[1],
            temperature_centi_c: i16::from_le_bytes([data[4], data[5]]),
            humidity_permille: (data[2] & Self::HUMIDITY != 0).then(|| u16_at(6)),
            wind_cm_s: (data[2] & Self::WIND != 0).then(|| u16_at(8)),
        })
    }

    /// The reading, stamped with the frame's receive time (readings are
    /// slow: the receive time is as good as the node's clock for them).
    /// The sensor id is `N<node>-E<index>`, e.g. `N09-E0`.
    pub fn reading(&self, time_ns: u64) -> crate::campaign::EnvReading {
        crate::campaign::EnvReading {
            time_ns,
            sensor: format!("N{:02}-E{}", self.node, self.sensor),
            temperature_c: self.temperature_centi_c as f64 / 100.0,
            humidity_pct: self.humidity_permille.map(|h| h as f64 / 10.0),
            wind_mps: self.wind_cm_s.map(|w| w as f64 / 100.0),
        }
    }
}

fn check_rows(rows: u8, channels: u8, format: SampleFormat) -> Result<(), FrameError> {
    if rows == 0 || rows as usize * channels as usize * format.bytes() > PAYLOAD_LEN {
        return Err(FrameError::BadRows {
            rows,
            channels,
            bytes: format.bytes(),
        });
    }
    Ok(())
}

fn check_channels(offset: u8, count: u8) -> Result<(), FrameError> {
    if count == 0 || count > MAX_CHANNELS {
        return Err(FrameError::BadChannelCount(count));
    }
    if offset as usize + count as usize > MAX_CHANNELS as usize {
        return Err(FrameError::BadChannelOffset { offset, count });
    }
    Ok(())
}

fn check_node(node: u8) -> Result<(), FrameError> {
    if node == 0 || node > MAX_NODE {
        return Err(FrameError::BadNode(node));
    }
    Ok(())
}

impl DataFrame {
    pub fn encode(&self) -> Result<CanFrame, FrameError> {
        check_node(self.node)?;
        check_channels(self.channel_offset, self.channel_count)?;
        check_rows(self.rows, self.channel_count, self.format)?;
        let n = self.rows as usize * self.channel_count as usize;
        if self.samples.len() != n {
            return Err(FrameError::SampleCount {
                samples: self.samples.len(),
                rows: self.rows,
                channels: self.channel_count,
            });
        }
        let mut d = [0u8; DATA_LEN];
        d[0] = LAYOUT_VERSION;
        d[1] = self.format.code();
        d[2] = self.channel_offset;
        d[3] = self.channel_count;
        d[4] = self.rows;
        d[6..8].copy_from_slice(&self.seq.to_le_bytes());
        d[8..16].copy_from_slice(&self.node_time_ns.to_le_bytes());
        let (lo, hi) = self.format.range();
        let w = self.format.bytes();
        for (i, &v) in self.samples.iter().enumerate() {
            if v < lo || v > hi {
                return Err(FrameError::SampleOutOfRange {
                    value: v,
                    format: self.format,
                });
            }
            let at = DATA_HEADER_LEN + i * w;
            d[at..at + w].copy_from_slice(&v.to_le_bytes()[..w]);
        }
        CanFrame::fd(can_id(MsgType::Data, self.node), false, true, false, &d)
    }

    fn decode(node: u8, data: &[u8]) -> Result<DataFrame, FrameError> {
        check_node(node)?;
        if data.len() != DATA_LEN {
            return Err(FrameError::WrongLength {
                what: "data",
                expected: DATA_LEN,
                got: data.len(),
            });
        }
        if data[0] != LAYOUT_VERSION {
            return Err(FrameError::BadVersion(data[0]));
        }
        let format = SampleFormat::from_code(data[1]).ok_or(FrameError::BadFormat(data[1]))?;
        let (offset, count, rows) = (data[2], data[3], data[4]);
        check_channels(offset, count)?;
        check_rows(rows, count, format)?;
        if data[5] != 0 {
            return Err(FrameError::NonZeroReserved {
                index: 5,
                value: data[5],
            });
        }
        let seq = u16::from_le_bytes([data[6], data[7]]);
        let node_time_ns = u64::from_le_bytes(data[8..16].try_into().expect("8 bytes"));
        let w = format.bytes();
        let n = rows as usize * count as usize;
        let end = DATA_HEADER_LEN + n * w;
        if let Some((i, &v)) = data.iter().enumerate().skip(end).find(|(_, &v)| v != 0) {
            return Err(FrameError::NonZeroPadding { index: i, value: v });
        }
        let samples = data[DATA_HEADER_LEN..end]
            .chunks_exact(w)
            .map(|c| match format {
                SampleFormat::I16 => i16::from_le_bytes([c[0], c[1]]) as i32,
                // Sign extension: put the 24 bits at the top of an i32, shift back.
                SampleFormat::I24 => i32::from_le_bytes([0, c[0], c[1], c[2]]) >> 8,
            })
            .collect();
        Ok(DataFrame {
            node,
            seq,
            node_time_ns,
            format,
            channel_offset: offset,
            channel_count: count,
            rows,
            samples,
        })
    }
}

impl AnnounceFrame {
    pub fn encode(&self) -> Result<CanFrame, FrameError> {
        check_node(self.node)?;
        check_channels(0, self.channels)?;
        check_rows(self.rows, self.channels.min(MAX_CHANNELS), self.format)?;
        check_announce_values(self.sample_rate_hz, self.scale)?;
        let mut d = [0u8; ANNOUNCE_LEN];
        d[0] = LAYOUT_VERSION;
        d[1] = self.format.code();
        d[2] = self.channels;
        d[3] = self.rows;
        d[4..8].copy_from_slice(&self.sample_rate_hz.to_le_bytes());
        d[8..12].copy_from_slice(&self.scale.to_le_bytes());
        d[12..16].copy_from_slice(&self.boot_count.to_le_bytes());
        CanFrame::fd(can_id(MsgType::Announce, self.node), false, true, false, &d)
    }

    fn decode(node: u8, data: &[u8]) -> Result<AnnounceFrame, FrameError> {
        check_node(node)?;
        if data.len() != ANNOUNCE_LEN {
            return Err(FrameError::WrongLength {
                what: "announce",
                expected: ANNOUNCE_LEN,
                got: data.len(),
            });
        }
        if data[0] != LAYOUT_VERSION {
            return Err(FrameError::BadVersion(data[0]));
        }
        let format = SampleFormat::from_code(data[1]).ok_or(FrameError::BadFormat(data[1]))?;
        let (channels, rows) = (data[2], data[3]);
        check_channels(0, channels)?;
        check_rows(rows, channels, format)?;
        let sample_rate_hz = u32::from_le_bytes(data[4..8].try_into().expect("4 bytes"));
        let scale = f32::from_le_bytes(data[8..12].try_into().expect("4 bytes"));
        check_announce_values(sample_rate_hz, scale)?;
        let boot_count = u32::from_le_bytes(data[12..16].try_into().expect("4 bytes"));
        Ok(AnnounceFrame {
            node,
            format,
            channels,
            rows,
            sample_rate_hz,
            scale,
            boot_count,
        })
    }
}

fn check_announce_values(rate: u32, scale: f32) -> Result<(), FrameError> {
    if rate == 0 {
        return Err(FrameError::BadRate(rate));
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(FrameError::BadScale(scale));
    }
    Ok(())
}

impl SyncFrame {
    /// Sync frames are classic CAN so that every controller on the bus,
    /// FD-capable or not, can take part in time keeping.
    pub fn encode(&self) -> CanFrame {
        CanFrame::classic(
            can_id(MsgType::Sync, 0),
            false,
            &self.host_time_ns.to_le_bytes(),
        )
        .expect("8 bytes and id 0 are valid")
    }
}

/// Decodes any frame of the layout.
pub fn decode(frame: &CanFrame) -> Result<Message, FrameError> {
    let (msg, node) = split_id(frame.id, frame.extended)?;
    let data = frame.data();
    match msg {
        MsgType::Sync => {
            if node != 0 {
                return Err(FrameError::SyncFromNode(node));
            }
            if data.len() != SYNC_LEN {
                return Err(FrameError::WrongLength {
                    what: "sync",
                    expected: SYNC_LEN,
                    got: data.len(),
                });
            }
            Ok(Message::Sync(SyncFrame {
                host_time_ns: u64::from_le_bytes(data.try_into().expect("8 bytes")),
            }))
        }
        MsgType::Data => {
            if !frame.fd {
                return Err(FrameError::NotFd { what: "data" });
            }
            DataFrame::decode(node, data).map(Message::Data)
        }
        MsgType::Announce => {
            if !frame.fd {
                return Err(FrameError::NotFd { what: "announce" });
            }
            AnnounceFrame::decode(node, data).map(Message::Announce)
        }
        MsgType::Environment => {
            if !frame.fd {
                return Err(FrameError::NotFd {
                    what: "environment",
                });
            }
            EnvFrame::decode(node, data).map(Message::Environment)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An environmental frame byte by byte from the documented layout: node
    /// 9, sensor 1, -12.34 degC, 87.5 % humidity, no wind.
    #[test]
    fn environment_frame_layout_is_as_documented() {
        let e = EnvFrame {
            node: 9,
            sensor: 1,
            temperature_centi_c: -1234,
            humidity_permille: Some(875),
            wind_cm_s: None,
        };
        let f = e.encode().unwrap();
        assert_eq!(f.id, 0x189);
        assert!(f.fd);
        let t = (-1234i16).to_le_bytes();
        assert_eq!(
            f.data(),
            &[1, 1, 1, 0, t[0], t[1], 0x6B, 0x03, 0, 0, 0, 0][..]
        );
        assert_eq!(decode(&f).unwrap(), Message::Environment(e));
        let r = e.reading(5);
        assert_eq!(r.sensor, "N09-E1");
        assert_eq!(r.temperature_c, -12.34);
        assert_eq!(r.humidity_pct, Some(87.5));
        assert_eq!(r.wind_mps, None);
        // A reserved bit, a wrong length, classic CAN: refused.
        let mut bad = f.data().to_vec();
        bad[2] |= 4;
        let b = CanFrame::fd(0x189, false, true, false, &bad).unwrap();
        assert!(matches!(
            decode(&b),
            Err(FrameError::NonZeroReserved { index: 2, .. })
        ));
        let mut absent = f.data().to_vec();
        absent[8] = 1; // wind bytes without the wind flag
        let b = CanFrame::fd(0x189, false, true, false, &absent).unwrap();
        assert!(matches!(
            decode(&b),
            Err(FrameError::NonZeroReserved { index: 8, .. })
        ));
        let b = CanFrame::fd(0x189, false, true, false, &bad[..8]).unwrap();
        assert!(matches!(decode(&b), Err(FrameError::WrongLength { .. })));
        let b = CanFrame::classic(0x189, false, &[1; 8]).unwrap();
        assert!(matches!(decode(&b), Err(FrameError::NotFd { .. })));
    }

    /// A data frame written out byte by byte from the documented layout:
    /// node 3, seq 0x1234, node time 0x0102030405060708 ns, i24, channels
    /// 0..3, 2 rows, samples [1, -1, 0x7FFFFF] and [-0x800000, 0x123456, -2].
    fn hand_data() -> Vec<u8> {
        let mut d = vec![
            0x01, // version
            0x02, // format i24
            0x00, // channel offset
            0x03, // channel count
            0x02, // rows
            0x00, // reserved
            0x34, 0x12, // seq LE
            0x08, 0x07, 0x06, 0x05, 0x04, 0x03, 0x02, 0x01, // node time LE
            0x01, 0x00, 0x00, // 1
            0xFF, 0xFF, 0xFF, // -1
            0xFF, 0xFF, 0x7F, // 0x7FFFFF
            0x00, 0x00, 0x80, // -0x800000
            0x56, 0x34, 0x12, // 0x123456
            0xFE, 0xFF, 0xFF, // -2
        ];
        d.resize(64, 0);
        d
    }

    #[test]
    fn ids_follow_the_documented_bits() {
        // Data from node 3 = 0b001_0000011 = 0x083, announce from node 127 = 0x17F.
        assert_eq!(can_id(MsgType::Data, 3), 0x083);
        assert_eq!(can_id(MsgType::Announce, 127), 0x17F);
        assert_eq!(can_id(MsgType::Sync, 0), 0x000);
        assert_eq!(split_id(0x083, false), Ok((MsgType::Data, 3)));
        assert_eq!(split_id(0x183, false), Ok((MsgType::Environment, 3)));
        assert_eq!(
            split_id(0x203, false),
            Err(FrameError::UnknownType {
                id: 0x203,
                msg_type: 4
            })
        );
        assert_eq!(split_id(0x083, true), Err(FrameError::ExtendedId(0x083)));
    }

    #[test]
    fn decodes_a_hand_built_data_frame() {
        let f = CanFrame::fd(0x083, false, true, false, &hand_data()).unwrap();
        let Message::Data(d) = decode(&f).unwrap() else {
            panic!("not data")
        };
        assert_eq!(d.node, 3);
        assert_eq!(d.seq, 0x1234);
        assert_eq!(d.node_time_ns, 0x0102_0304_0506_0708);
        assert_eq!(d.format, SampleFormat::I24);
        assert_eq!((d.channel_offset, d.channel_count, d.rows), (0, 3, 2));
        assert_eq!(d.samples, vec![1, -1, 0x7F_FFFF, -0x80_0000, 0x12_3456, -2]);
        // And the encoder produces exactly the hand-built bytes.
        assert_eq!(d.encode().unwrap().data(), &hand_data()[..]);
    }

    #[test]
    fn decodes_a_hand_built_i16_frame() {
        let mut d = vec![1, 1, 2, 1, 3, 0, 0xFF, 0xFF, 0x10, 0, 0, 0, 0, 0, 0, 0];
        d.extend_from_slice(&[0x00, 0x80, 0xFF, 0x7F, 0x05, 0x00]); // -32768, 32767, 5
        d.resize(64, 0);
        let f = CanFrame::fd(0x0FF, false, false, false, &d).unwrap();
        let Message::Data(df) = decode(&f).unwrap() else {
            panic!("not data")
        };
        assert_eq!(df.node, 0x7F);
        assert_eq!(df.seq, 0xFFFF);
        assert_eq!(df.node_time_ns, 16);
        assert_eq!((df.channel_offset, df.channel_count, df.rows), (2, 1, 3));
        assert_eq!(df.samples, vec![-32768, 32767, 5]);
    }

    #[test]
    fn decodes_hand_built_announce_and_sync() {
        let scale = 1.0e-6f32.to_le_bytes();
        let mut d = vec![1, 2, 3, 5, 0x00, 0x14, 0x00, 0x00]; // 5120 = 0x1400
        d.extend_from_slice(&scale);
        d.extend_from_slice(&[7, 0, 0, 0]);
        let f = CanFrame::fd(0x105, false, true, false, &d).unwrap();
        assert_eq!(
            decode(&f).unwrap(),
            Message::Announce(AnnounceFrame {
                node: 5,
                format: SampleFormat::I24,
                channels: 3,
                rows: 5,
                sample_rate_hz: 5120,
                scale: 1.0e-6,
                boot_count: 7
            })
        );
        let s = CanFrame::classic(0x000, false, &[0x00, 0xCA, 0x9A, 0x3B, 0, 0, 0, 0]).unwrap();
        assert_eq!(
            decode(&s).unwrap(),
            Message::Sync(SyncFrame {
                host_time_ns: 1_000_000_000
            })
        );
        assert_eq!(
            SyncFrame {
                host_time_ns: 1_000_000_000
            }
            .encode(),
            s
        );
    }

    fn with(byte: usize, v: u8) -> CanFrame {
        let mut d = hand_data();
        d[byte] = v;
        CanFrame::fd(0x083, false, true, false, &d).unwrap()
    }

    #[test]
    fn every_malformed_case_has_its_error() {
        assert_eq!(decode(&with(0, 2)), Err(FrameError::BadVersion(2)));
        assert_eq!(decode(&with(1, 9)), Err(FrameError::BadFormat(9)));
        assert_eq!(decode(&with(3, 0)), Err(FrameError::BadChannelCount(0)));
        assert_eq!(decode(&with(3, 17)), Err(FrameError::BadChannelCount(17)));
        assert_eq!(
            decode(&with(2, 14)),
            Err(FrameError::BadChannelOffset {
                offset: 14,
                count: 3
            })
        );
        // 6 rows x 3 channels x 3 bytes = 54 > 48.
        assert_eq!(
            decode(&with(4, 6)),
            Err(FrameError::BadRows {
                rows: 6,
                channels: 3,
                bytes: 3
            })
        );
        assert!(matches!(
            decode(&with(4, 0)),
            Err(FrameError::BadRows { rows: 0, .. })
        ));
        assert_eq!(
            decode(&with(5, 1)),
            Err(FrameError::NonZeroReserved { index: 5, value: 1 })
        );
        assert_eq!(
            decode(&with(40, 0xAA)),
            Err(FrameError::NonZeroPadding {
                index: 40,
                value: 0xAA
            })
        );
        let short = CanFrame::fd(0x083, false, true, false, &hand_data()[..48]).unwrap();
        assert_eq!(
            decode(&short),
            Err(FrameError::WrongLength {
                what: "data",
                expected: 64,
                got: 48
            })
        );
        let classic = CanFrame::classic(0x083, false, &[1; 8]).unwrap();
        assert_eq!(decode(&classic), Err(FrameError::NotFd { what: "data" }));
        let from_host = CanFrame::fd(0x080, false, true, false, &hand_data()).unwrap();
        assert_eq!(decode(&from_host), Err(FrameError::BadNode(0)));
        let bad_sync = CanFrame::classic(0x001, false, &[0; 8]).unwrap();
        assert_eq!(decode(&bad_sync), Err(FrameError::SyncFromNode(1)));
        let short_sync = CanFrame::classic(0x000, false, &[0; 4]).unwrap();
        assert!(matches!(
            decode(&short_sync),
            Err(FrameError::WrongLength { got: 4, .. })
        ));
        assert_eq!(
            CanFrame::fd(1, false, false, false, &[0; 13]),
            Err(FrameError::InvalidFdLength(13))
        );
        assert_eq!(
            CanFrame::classic(1, false, &[0; 9]),
            Err(FrameError::ClassicTooLong(9))
        );
        assert_eq!(
            CanFrame::classic(0x800, false, &[]),
            Err(FrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        let mut a = vec![1, 2, 3, 5, 0, 0x14, 0, 0];
        a.extend_from_slice(&f32::NAN.to_le_bytes());
        a.extend_from_slice(&[0; 4]);
        let ann = CanFrame::fd(0x105, false, true, false, &a).unwrap();
        assert!(matches!(decode(&ann), Err(FrameError::BadScale(_))));
    }

    #[test]
    fn encoder_rejects_what_decoder_would() {
        let mut d = DataFrame {
            node: 1,
            seq: 0,
            node_time_ns: 0,
            format: SampleFormat::I16,
            channel_offset: 0,
            channel_count: 1,
            rows: 1,
            samples: vec![40_000],
        };
        assert!(matches!(
            d.encode(),
            Err(FrameError::SampleOutOfRange { value: 40_000, .. })
        ));
        d.samples = vec![1, 2];
        assert!(matches!(
            d.encode(),
            Err(FrameError::SampleCount { samples: 2, .. })
        ));
        d.node = 0;
        assert_eq!(d.encode(), Err(FrameError::BadNode(0)));
    }

    #[test]
    fn round_trips_extremes_of_both_formats() {
        for format in [SampleFormat::I16, SampleFormat::I24] {
            let (lo, hi) = format.range();
            for channels in [1u8, 3, 8, 16] {
                let rows = format.max_rows(channels) as u8;
                let n = rows as usize * channels as usize;
                let samples: Vec<i32> = (0..n)
                    .map(|i| match i % 4 {
                        0 => lo,
                        1 => hi,
                        2 => -1,
                        _ => (i as i32 * 7919) % hi,
                    })
                    .collect();
                let d = DataFrame {
                    node: 9,
                    seq: 65535,
                    node_time_ns: u64::MAX,
                    format,
                    channel_offset: MAX_CHANNELS - channels,
                    channel_count: channels,
                    rows,
                    samples,
                };
                assert_eq!(decode(&d.encode().unwrap()).unwrap(), Message::Data(d));
            }
        }
    }
}
