//! `candump -l` log files: one frame a line,
//! `(1700000000.123456) can0 083##1<128 hex digits>` for CAN FD (`##`, one hex
//! digit of flags: 1 = BRS, 2 = ESI, 4 = FDF, then the data) and
//! `(1700000000.123456) can0 123#DEADBEEF` for classic CAN. An id of 3 hex digits
//! is standard (11-bit), of 8 digits extended (29-bit), as candump writes them.
//! Remote and error frames are reported as unsupported lines.

use super::frame::{CanFrame, FrameError};
use std::io::{self, BufRead, Write};

/// One line of a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogLine {
    /// Receive time, ns since the Unix epoch (the log keeps microseconds).
    pub time_ns: u64,
    pub iface: String,
    pub frame: CanFrame,
}

/// What is wrong with one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineError {
    #[error("no `(seconds.fraction)` timestamp")]
    BadTimestamp,
    #[error("no interface name")]
    MissingInterface,
    #[error("no `id#data` frame")]
    MissingFrame,
    #[error("id {0:?} is not 3 or 8 hex digits")]
    BadId(String),
    #[error("data is not an even number of hex digits")]
    BadData,
    #[error("CAN FD flags {0:?} are not one hex digit")]
    BadFlags(String),
    #[error("{0} frames are not supported")]
    Unsupported(&'static str),
    #[error("unexpected text after the frame")]
    TrailingText,
    #[error("line longer than {MAX_LINE} bytes (skipped to its end)")]
    TooLong,
    #[error("line is not text (UTF-8)")]
    NotText,
    #[error(transparent)]
    Frame(#[from] FrameError),
}

#[derive(Debug, thiserror::Error)]
pub enum CandumpError {
    #[error("candump line {line}: {kind}")]
    Line { line: usize, kind: LineError },
    #[error("reading candump log: {0}")]
    Io(#[from] io::Error),
}

fn hex_bytes(s: &str) -> Result<Vec<u8>, LineError> {
    if !s.len().is_multiple_of(2) || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(LineError::BadData);
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).map_err(|_| LineError::BadData))
        .collect()
}

fn parse_time(tok: &str) -> Result<u64, LineError> {
    let inner = tok
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or(LineError::BadTimestamp)?;
    let (sec, frac) = inner.split_once('.').ok_or(LineError::BadTimestamp)?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if !digits(sec) || !digits(frac) || frac.len() > 9 {
        return Err(LineError::BadTimestamp);
    }
    let sec: u64 = sec.parse().map_err(|_| LineError::BadTimestamp)?;
    let frac_ns: u64 = format!("{frac:0<9}")
        .parse()
        .map_err(|_| LineError::BadTimestamp)?;
    sec.checked_mul(1_000_000_000)
        .and_then(|s| s.checked_add(frac_ns))
        .ok_or(LineError::BadTimestamp)
}

/// Parses one line (without its newline).
pub fn parse_line(line: &str) -> Result<LogLine, LineError> {
    let mut it = line.split_ascii_whitespace();
    let time_ns = parse_time(it.next().ok_or(LineError::BadTimestamp)?)?;
    let iface = it.next().ok_or(LineError::MissingInterface)?.to_string();
    let frame_tok = it.next().ok_or(LineError::MissingFrame)?;
    if it.next().is_some() {
        return Err(LineError::TrailingText);
    }
    let (id_s, rest) = frame_tok.split_once('#').ok_or(LineError::MissingFrame)?;
    if !id_s.bytes().all(|b| b.is_ascii_hexdigit()) || !(id_s.len() == 3 || id_s.len() == 8) {
        return Err(LineError::BadId(id_s.to_string()));
    }
    let id = u32::from_str_radix(id_s, 16).map_err(|_| LineError::BadId(id_s.to_string()))?;
    let extended = id_s.len() == 8;
    if extended && id & 0x2000_0000 != 0 {
        return Err(LineError::Unsupported("error"));
    }
    if extended && id > 0x1FFF_FFFF {
        return Err(LineError::BadId(id_s.to_string()));
    }
    let frame = if let Some(fd) = rest.strip_prefix('#') {
        let mut chars = fd.chars();
        let flag_c = chars.next().ok_or(LineError::BadFlags(String::new()))?;
        let flags = flag_c
            .to_digit(16)
            .ok_or(LineError::BadFlags(flag_c.to_string()))?;
        let data = hex_bytes(chars.as_str())?;
        CanFrame::fd(id, extended, flags & 1 != 0, flags & 2 != 0, &data)?
    } else if rest.starts_with(['R', 'r']) {
        return Err(LineError::Unsupported("remote"));
    } else {
        CanFrame::classic(id, extended, &hex_bytes(rest)?)?
    };
    Ok(LogLine {
        time_ns,
        iface,
        frame,
    })
}

/// Formats one line the way `candump -l` does (time truncated to microseconds).
pub fn format_line(l: &LogLine) -> String {
    use std::fmt::Write as _;
    let f = &l.frame;
    let mut s = format!(
        "({}.{:06}) {} ",
        l.time_ns / 1_000_000_000,
        (l.time_ns % 1_000_000_000) / 1_000,
        l.iface
    );
    if f.extended {
        let _ = write!(s, "{:08X}", f.id);
    } else {
        let _ = write!(s, "{:03X}", f.id);
    }
    s.push('#');
    if f.fd {
        s.push('#');
        let _ = write!(s, "{:X}", u8::from(f.brs) | (u8::from(f.esi) << 1));
    }
    for b in f.data() {
        let _ = write!(s, "{b:02X}");
    }
    s
}

/// Writes lines, each followed by `\n`.
pub fn write_log<'a, W: Write>(
    w: &mut W,
    lines: impl IntoIterator<Item = &'a LogLine>,
) -> io::Result<()> {
    for l in lines {
        writeln!(w, "{}", format_line(l))?;
    }
    Ok(())
}

/// Longest line read: a CAN FD line is under 200 bytes; anything longer is
/// not candump's, and reading it whole would let one newline-free file take
/// all memory.
pub const MAX_LINE: usize = 4096;

/// Reads a log line by line. A bad line is an `Err` carrying its (1-based)
/// number; the iterator goes on after it, so the caller chooses to skip or stop.
/// Blank lines are skipped.
pub struct Reader<R> {
    inner: R,
    line: usize,
    buf: Vec<u8>,
}

impl<R: BufRead> Reader<R> {
    pub fn new(inner: R) -> Self {
        Reader {
            inner,
            line: 0,
            buf: Vec::new(),
        }
    }
}

impl<R: BufRead> Iterator for Reader<R> {
    type Item = Result<LogLine, CandumpError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            self.buf.clear();
            let mut limited = io::Read::take(&mut self.inner, MAX_LINE as u64 + 1);
            match limited.read_until(b'\n', &mut self.buf) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(e) => return Some(Err(e.into())),
            }
            self.line += 1;
            let bad = |kind| {
                Some(Err(CandumpError::Line {
                    line: self.line,
                    kind,
                }))
            };
            if self.buf.len() > MAX_LINE && self.buf.last() != Some(&b'\n') {
                if let Err(e) = skip_line(&mut self.inner) {
                    return Some(Err(e.into()));
                }
                return bad(LineError::TooLong);
            }
            let Ok(t) = std::str::from_utf8(&self.buf) else {
                return bad(LineError::NotText);
            };
            let t = t.trim();
            if t.is_empty() {
                continue;
            }
            return Some(parse_line(t).map_err(|kind| CandumpError::Line {
                line: self.line,
                kind,
            }));
        }
    }
}

/// Consumes the rest of a line (up to and with its newline) without keeping it.
fn skip_line<R: BufRead>(r: &mut R) -> io::Result<()> {
    loop {
        let buf = r.fill_buf()?;
        if buf.is_empty() {
            return Ok(());
        }
        if let Some(i) = buf.iter().position(|&b| b == b'\n') {
            r.consume(i + 1);
            return Ok(());
        }
        let n = buf.len();
        r.consume(n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A line of 10 MB without a newline costs one error and at most
    /// MAX_LINE of memory; non-UTF-8 is one bad line; the lines after both
    /// are read.
    #[test]
    fn long_and_binary_lines_are_bad_lines_and_reading_goes_on() {
        let good = "(1700000000.000001) can0 123#DEADBEEF\n";
        let mut log = good.as_bytes().to_vec();
        log.extend(std::iter::repeat_n(b'x', 10 << 20));
        log.push(b'\n');
        log.extend_from_slice(b"(17\xff\xfe) can0 123#00\n");
        log.extend_from_slice(good.as_bytes());
        let mut r = Reader::new(&log[..]);
        assert!(r.next().unwrap().is_ok());
        assert!(r.buf.capacity() <= 2 * MAX_LINE);
        let e = r.next().unwrap().unwrap_err();
        assert!(
            matches!(
                e,
                CandumpError::Line {
                    line: 2,
                    kind: LineError::TooLong
                }
            ),
            "{e}"
        );
        assert!(
            r.buf.capacity() <= 2 * MAX_LINE + 64,
            "{}",
            r.buf.capacity()
        );
        let e = r.next().unwrap().unwrap_err();
        assert!(
            matches!(
                e,
                CandumpError::Line {
                    line: 3,
                    kind: LineError::NotText
                }
            ),
            "{e}"
        );
        assert_eq!(
            r.next().unwrap().unwrap().time_ns,
            1_700_000_000_000_001_000
        );
        assert!(r.next().is_none());
    }

    #[test]
    fn parses_hand_written_lines() {
        let l = parse_line("(1700000000.123456) can0 123#DEADBEEF").unwrap();
        assert_eq!(l.time_ns, 1_700_000_000_123_456_000);
        assert_eq!(l.iface, "can0");
        assert_eq!(
            (l.frame.id, l.frame.extended, l.frame.fd),
            (0x123, false, false)
        );
        assert_eq!(l.frame.data(), &[0xDE, 0xAD, 0xBE, 0xEF]);

        let l = parse_line("(0.5) vcan1 12345678##1AABBCC00112233").unwrap();
        assert_eq!(l.time_ns, 500_000_000);
        assert_eq!(
            (l.frame.id, l.frame.extended, l.frame.fd),
            (0x1234_5678, true, true)
        );
        assert!(l.frame.brs && !l.frame.esi);
        assert_eq!(l.frame.data(), &[0xAA, 0xBB, 0xCC, 0x00, 0x11, 0x22, 0x33]);

        let l = parse_line("(1.000001) can0 083##3").unwrap();
        assert!(l.frame.fd && l.frame.brs && l.frame.esi && l.frame.data().is_empty());
        let l = parse_line("(1.0) can0 7FF#").unwrap();
        assert_eq!((l.frame.id, l.frame.data().len()), (0x7FF, 0));
    }

    #[test]
    fn bad_lines_say_what_is_wrong() {
        let e = |s: &str| parse_line(s).unwrap_err();
        assert_eq!(e("1700000000.1 can0 123#00"), LineError::BadTimestamp);
        assert_eq!(e("(17x.1) can0 123#00"), LineError::BadTimestamp);
        assert_eq!(e("(1.1)"), LineError::MissingInterface);
        assert_eq!(e("(1.1) can0"), LineError::MissingFrame);
        assert_eq!(e("(1.1) can0 12#00"), LineError::BadId("12".into()));
        assert_eq!(
            e("(1.1) can0 800#00"),
            LineError::Frame(FrameError::IdOutOfRange {
                id: 0x800,
                extended: false
            })
        );
        assert_eq!(e("(1.1) can0 123#0"), LineError::BadData);
        assert_eq!(e("(1.1) can0 123#0G"), LineError::BadData);
        assert_eq!(
            e("(1.1) can0 123#001122334455667788"),
            LineError::Frame(FrameError::ClassicTooLong(9))
        );
        assert_eq!(e("(1.1) can0 123##X00"), LineError::BadFlags("X".into()));
        assert_eq!(
            e("(1.1) can0 123##100000000000000000000"),
            LineError::Frame(FrameError::InvalidFdLength(10))
        );
        assert_eq!(e("(1.1) can0 123#R"), LineError::Unsupported("remote"));
        assert_eq!(
            e("(1.1) can0 20000080#0000000000000000"),
            LineError::Unsupported("error")
        );
        assert_eq!(e("(1.1) can0 123#00 extra"), LineError::TrailingText);
    }

    #[test]
    fn reader_numbers_bad_lines_and_goes_on() {
        let log = "(1.000000) can0 001#01\n\n(1.000100) can0 zz#01\n(1.000200) can0 002#02\n";
        let got: Vec<_> = Reader::new(log.as_bytes()).collect();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0].as_ref().unwrap().frame.id, 1);
        match &got[1] {
            Err(CandumpError::Line { line, kind }) => {
                assert_eq!(*line, 3);
                assert_eq!(*kind, LineError::BadId("zz".into()));
            }
            other => panic!("expected a line error, got {other:?}"),
        }
        assert_eq!(got[2].as_ref().unwrap().time_ns, 1_000_200_000);
    }

    #[test]
    fn round_trips_through_text() {
        let frames = [
            CanFrame::classic(0x123, false, &[0xDE, 0xAD]).unwrap(),
            CanFrame::classic(0x1ABC_DEF0, true, &[]).unwrap(),
            CanFrame::fd(0x083, false, true, false, &[0x5A; 64]).unwrap(),
            CanFrame::fd(
                0x0000_0083,
                true,
                false,
                true,
                &(0..12).collect::<Vec<u8>>(),
            )
            .unwrap(),
        ];
        let lines: Vec<LogLine> = frames
            .iter()
            .enumerate()
            .map(|(i, f)| LogLine {
                time_ns: 1_700_000_000_000_000_000 + i as u64 * 976_000,
                iface: "can0".into(),
                frame: f.clone(),
            })
            .collect();
        let mut text = Vec::new();
        write_log(&mut text, &lines).unwrap();
        let text = String::from_utf8(text).unwrap();
        assert!(text.starts_with(
            "(1700000000.000000) can0 123#DEAD\n(1700000000.000976) can0 1ABCDEF0#\n"
        ));
        assert!(text.contains(" 083##15A5A"));
        assert!(text.contains(" 00000083##2000102"));
        let back: Vec<LogLine> = Reader::new(text.as_bytes()).map(|r| r.unwrap()).collect();
        assert_eq!(back, lines);
    }
}
