//! OMG CDR (XCDR1, "plain CDR") as ROS 2 serialises messages: a 4-byte encapsulation
//! header (`00 00` big endian or `00 01` little endian, then two option bytes), then
//! the fields, each primitive aligned to its own size (8 at most) counted from the end
//! of the header. Strings are a `u32` length that counts the terminating NUL, the
//! bytes, the NUL; sequences are a `u32` count, then the elements.

/// Byte order of a CDR stream (or of a PointCloud2's data).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endianness {
    /// Most significant byte first.
    Big,
    /// Least significant byte first.
    Little,
}

/// Why a payload cannot be decoded. `at` is a byte offset after the 4-byte header.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// The payload is shorter than the encapsulation header.
    #[error("payload of {len} bytes is shorter than the 4-byte CDR encapsulation header")]
    NoHeader {
        /// Its length.
        len: usize,
    },
    /// An encapsulation other than plain CDR.
    #[error("unsupported CDR encapsulation {kind:#06x}: plain CDR (0x0000 big endian, 0x0001 little endian) is what ROS 2 sends")]
    Encapsulation {
        /// The encapsulation id.
        kind: u16,
    },
    /// The payload ends inside a field.
    #[error("truncated at {what}: {need} bytes needed at offset {at}, the payload ends at {len}")]
    Truncated {
        /// The field.
        what: &'static str,
        /// Where it starts.
        at: usize,
        /// Bytes it needs.
        need: usize,
        /// Bytes in the payload.
        len: usize,
    },
    /// A sequence longer than what is left of the payload.
    #[error("{what}: a sequence of {count} elements cannot fit in the {left} bytes left")]
    Length {
        /// The field.
        what: &'static str,
        /// Its declared length.
        count: u32,
        /// Bytes left.
        left: usize,
    },
    /// A string without its terminating NUL.
    #[error("{what}: string is not NUL-terminated")]
    Unterminated {
        /// The field.
        what: &'static str,
    },
    /// A string that is not UTF-8.
    #[error("{what}: string is not UTF-8")]
    Utf8 {
        /// The field.
        what: &'static str,
    },
    /// A value the message does not allow.
    #[error("{0}")]
    Invalid(String),
}

/// Reads one CDR message.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
    endian: Endianness,
}

macro_rules! read_prim {
    ($name:ident, $t:ty, $n:expr) => {
        /// Reads one value of this type (aligned).
        pub fn $name(&mut self, what: &'static str) -> Result<$t, CdrError> {
            let b: [u8; $n] = self.take_aligned(what)?;
            Ok(match self.endian {
                Endianness::Big => <$t>::from_be_bytes(b),
                Endianness::Little => <$t>::from_le_bytes(b),
            })
        }
    };
}

impl<'a> CdrReader<'a> {
    /// Starts after the encapsulation header of `payload`.
    pub fn new(payload: &'a [u8]) -> Result<Self, CdrError> {
        if payload.len() < 4 {
            return Err(CdrError::NoHeader { len: payload.len() });
        }
        let kind = u16::from_be_bytes([payload[0], payload[1]]);
        let endian = match kind {
            0x0000 => Endianness::Big,
            0x0001 => Endianness::Little,
            _ => return Err(CdrError::Encapsulation { kind }),
        };
        Ok(Self { buf: &payload[4..], pos: 0, endian })
    }

    /// The payload's byte order.
    pub fn endianness(&self) -> Endianness {
        self.endian
    }

    /// Bytes left after the current position.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn align(&mut self, what: &'static str, to: usize) -> Result<(), CdrError> {
        let pad = (to - self.pos % to) % to;
        if pad > self.remaining() {
            return Err(CdrError::Truncated { what, at: self.pos, need: pad, len: self.buf.len() });
        }
        self.pos += pad;
        Ok(())
    }

    fn take_aligned<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], CdrError> {
        self.align(what, N)?;
        let b = self.bytes(what, N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }

    /// `n` raw bytes (no alignment).
    pub fn bytes(&mut self, what: &'static str, n: usize) -> Result<&'a [u8], CdrError> {
        if n > self.remaining() {
            return Err(CdrError::Truncated { what, at: self.pos, need: n, len: self.buf.len() });
        }
        let b = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(b)
    }

    /// Reads one byte.
    pub fn u8(&mut self, what: &'static str) -> Result<u8, CdrError> {
        Ok(self.bytes(what, 1)?[0])
    }

    /// Reads a boolean (one byte, 0 or 1).
    pub fn bool(&mut self, what: &'static str) -> Result<bool, CdrError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(CdrError::Invalid(format!("{what}: boolean byte is {v}, not 0 or 1"))),
        }
    }

    read_prim!(u16, u16, 2);
    read_prim!(u32, u32, 4);
    read_prim!(i32, i32, 4);
    read_prim!(u64, u64, 8);
    read_prim!(f32, f32, 4);
    read_prim!(f64, f64, 8);

    /// A sequence count, checked against what is left so a corrupt count cannot ask for
    /// a huge allocation: every element takes at least `min_element_bytes`.
    pub fn seq_len(&mut self, what: &'static str, min_element_bytes: usize) -> Result<usize, CdrError> {
        let count = self.u32(what)?;
        let left = self.remaining();
        if (count as usize).saturating_mul(min_element_bytes.max(1)) > left {
            return Err(CdrError::Length { what, count, left });
        }
        Ok(count as usize)
    }

    /// A string (a length of 0 is taken as the empty string, as some writers send it).
    pub fn string(&mut self, what: &'static str) -> Result<String, CdrError> {
        let n = self.seq_len(what, 1)?;
        if n == 0 {
            return Ok(String::new());
        }
        let b = self.bytes(what, n)?;
        let (text, nul) = b.split_at(n - 1);
        if nul != [0] {
            return Err(CdrError::Unterminated { what });
        }
        String::from_utf8(text.to_vec()).map_err(|_| CdrError::Utf8 { what })
    }

    /// `N` consecutive `f64`s (a fixed-size array).
    pub fn f64_array<const N: usize>(&mut self, what: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }
}

/// Writes one CDR message, header first.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
    endian: Endianness,
}

macro_rules! write_prim {
    ($name:ident, $t:ty) => {
        /// Writes one value of this type (aligned).
        pub fn $name(&mut self, v: $t) -> &mut Self {
            self.align(std::mem::size_of::<$t>());
            match self.endian {
                Endianness::Big => self.buf.extend_from_slice(&v.to_be_bytes()),
                Endianness::Little => self.buf.extend_from_slice(&v.to_le_bytes()),
            }
            self
        }
    };
}

impl CdrWriter {
    /// A writer with the encapsulation header of `endian`.
    pub fn new(endian: Endianness) -> Self {
        let kind: u8 = match endian {
            Endianness::Big => 0,
            Endianness::Little => 1,
        };
        Self { buf: vec![0, kind, 0, 0], endian }
    }

    fn align(&mut self, to: usize) {
        let pos = self.buf.len() - 4;
        let pad = (to - pos % to) % to;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes one byte.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    /// Writes a boolean.
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(u8::from(v))
    }

    write_prim!(u16, u16);
    write_prim!(u32, u32);
    write_prim!(i32, i32);
    write_prim!(u64, u64);
    write_prim!(f32, f32);
    write_prim!(f64, f64);

    /// Writes a string with its length and terminating NUL.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// Raw bytes (no alignment), e.g. the body of a `uint8[]` after its count.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.buf.extend_from_slice(b);
        self
    }

    /// The payload.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_round_trip_with_alignment_in_both_byte_orders() {
        for endian in [Endianness::Little, Endianness::Big] {
            let mut w = CdrWriter::new(endian);
            w.u8(7).f64(-1.5).string("map").u16(513).u32(70_000).bool(true).i32(-3).f32(0.25).u64(u64::MAX);
            let bytes = w.finish();
            // u8 at 0, f64 aligned to 8, string length at 16, "map\0" at 20, u16 at 24...
            assert_eq!(bytes[4 + 8..4 + 16], if endian == Endianness::Little { (-1.5f64).to_le_bytes() } else { (-1.5f64).to_be_bytes() });
            let mut r = CdrReader::new(&bytes).unwrap();
            assert_eq!(r.endianness(), endian);
            assert_eq!(r.u8("a").unwrap(), 7);
            assert_eq!(r.f64("b").unwrap(), -1.5);
            assert_eq!(r.string("c").unwrap(), "map");
            assert_eq!(r.u16("d").unwrap(), 513);
            assert_eq!(r.u32("e").unwrap(), 70_000);
            assert!(r.bool("f").unwrap());
            assert_eq!(r.i32("g").unwrap(), -3);
            assert_eq!(r.f32("h").unwrap(), 0.25);
            assert_eq!(r.u64("i").unwrap(), u64::MAX);
            assert_eq!(r.remaining(), 0);
        }
    }

    #[test]
    fn malformed_streams_are_named_errors() {
        assert_eq!(CdrReader::new(&[0, 1]).unwrap_err(), CdrError::NoHeader { len: 2 });
        assert_eq!(CdrReader::new(&[0, 7, 0, 0]).unwrap_err(), CdrError::Encapsulation { kind: 7 });
        let mut r = CdrReader::new(&[0, 1, 0, 0, 1, 2]).unwrap();
        assert!(matches!(r.u32("stamp.sec"), Err(CdrError::Truncated { what: "stamp.sec", need: 4, .. })));
        // A string count far beyond the payload is refused before any allocation.
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f, b'a']).unwrap();
        assert!(matches!(r.string("frame_id"), Err(CdrError::Length { count: 0x7fff_ffff, .. })));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b']).unwrap();
        assert_eq!(r.string("frame_id"), Err(CdrError::Unterminated { what: "frame_id" }));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2, 0, 0, 0, 0xff, 0]).unwrap();
        assert_eq!(r.string("frame_id"), Err(CdrError::Utf8 { what: "frame_id" }));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2]).unwrap();
        assert!(matches!(r.bool("is_dense"), Err(CdrError::Invalid(_))));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(r.string("empty").unwrap(), "");
    }
}
