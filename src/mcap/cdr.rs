//! A small reader for the OMG CDR serialisation ROS 2 uses for its messages.
//!
//! A serialised message starts with a 4-byte encapsulation header: byte 0 is zero, byte 1
//! names the representation, bytes 2–3 are options (ignored). vigil reads the plain
//! representations:
//!
//! | kind     | name      | byte order | largest alignment |
//! |----------|-----------|------------|-------------------|
//! | `0x0000` | CDR_BE    | big        | 8                 |
//! | `0x0001` | CDR_LE    | little     | 8                 |
//! | `0x0006` | CDR2_BE   | big        | 4                 |
//! | `0x0007` | CDR2_LE   | little     | 4                 |
//!
//! Every primitive is aligned to its own size (capped by the largest alignment) counted from
//! the first byte after the header. A string is a `uint32` length that counts its NUL
//! terminator, the bytes and the NUL; a sequence is a `uint32` element count and the
//! elements; a fixed array is its elements alone. Parameter-list and delimited
//! representations (mutable / appendable XTypes) are refused with an error naming them.
//!
//! Nothing here panics on malformed input: every read checks the bytes left, and every error
//! names the field being read and the byte offset.

use std::fmt;

/// A decoding error: the field being read, the byte offset (from the start of the
/// serialised message, header included) and what was wrong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct CdrError {
    /// The field being read (e.g. `header.stamp.sec`).
    pub field: String,
    /// Byte offset from the start of the message.
    pub offset: usize,
    /// What was wrong.
    pub reason: String,
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "field {} (byte {}): {}",
            self.field, self.offset, self.reason
        )
    }
}

impl std::error::Error for CdrError {}

/// Bytes of the encapsulation header.
pub(crate) const HEADER_LEN: usize = 4;

/// Reads one serialised message front to back.
#[derive(Clone, Debug)]
pub(crate) struct CdrReader<'a> {
    /// The payload after the encapsulation header (alignment origin).
    buf: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
}

fn kind_name(kind: u16) -> &'static str {
    match kind {
        0x0000 => "CDR_BE",
        0x0001 => "CDR_LE",
        0x0002 => "PL_CDR_BE (parameter list)",
        0x0003 => "PL_CDR_LE (parameter list)",
        0x0006 => "CDR2_BE",
        0x0007 => "CDR2_LE",
        0x0008 => "D_CDR2_BE (delimited)",
        0x0009 => "D_CDR2_LE (delimited)",
        0x000a => "PL_CDR2_BE (parameter list)",
        0x000b => "PL_CDR2_LE (parameter list)",
        _ => "unknown",
    }
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header of `data` and positions the reader after it.
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < HEADER_LEN {
            return Err(CdrError {
                field: "(encapsulation header)".into(),
                offset: 0,
                reason: format!(
                    "the message has {} bytes, fewer than the 4-byte CDR encapsulation header",
                    data.len()
                ),
            });
        }
        let kind = u16::from_be_bytes([data[0], data[1]]);
        let (little, max_align) = match kind {
            0x0000 => (false, 8),
            0x0001 => (true, 8),
            0x0006 => (false, 4),
            0x0007 => (true, 4),
            _ => {
                return Err(CdrError {
                    field: "(encapsulation header)".into(),
                    offset: 0,
                    reason: format!(
                        "representation 0x{kind:04x} ({}) is not supported: vigil reads plain CDR \
                         (0x0000 big-endian, 0x0001 little-endian) and plain XCDR2 (0x0006, 0x0007)",
                        kind_name(kind)
                    ),
                })
            }
        };
        Ok(Self {
            buf: &data[HEADER_LEN..],
            pos: 0,
            little,
            max_align,
        })
    }

    /// Whether the payload is little-endian.
    #[cfg(test)]
    pub fn little_endian(&self) -> bool {
        self.little
    }

    /// Byte offset in the whole message (header included).
    pub fn offset(&self) -> usize {
        self.pos + HEADER_LEN
    }

    /// Payload bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn err(&self, field: &str, reason: String) -> CdrError {
        CdrError {
            field: field.to_string(),
            offset: self.offset(),
            reason,
        }
    }

    fn align(&mut self, size: usize, field: &str) -> Result<(), CdrError> {
        let a = size.min(self.max_align);
        let pad = (a - self.pos % a) % a;
        if pad > self.remaining() {
            return Err(self.err(
                field,
                format!(
                    "the message ends inside the padding before it ({} bytes left, {pad} needed)",
                    self.remaining()
                ),
            ));
        }
        self.pos += pad;
        Ok(())
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], CdrError> {
        if n > self.remaining() {
            return Err(self.err(
                field,
                format!(
                    "the message ends early: {n} bytes needed, {} left",
                    self.remaining()
                ),
            ));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn prim<const N: usize>(&mut self, field: &str) -> Result<[u8; N], CdrError> {
        self.align(N, field)?;
        let s = self.take(N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    /// A `uint8`.
    pub fn u8(&mut self, field: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, field)?[0])
    }

    /// A `bool`: one byte, 0 or 1 (anything else is an error).
    pub fn bool(&mut self, field: &str) -> Result<bool, CdrError> {
        let at = self.offset();
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(CdrError {
                field: field.into(),
                offset: at,
                reason: format!("a bool must be 0 or 1, found {v}"),
            }),
        }
    }

    /// A `uint32` (aligned to 4).
    pub fn u32(&mut self, field: &str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.prim::<4>(field)?))
    }

    /// An `int32` (aligned to 4).
    pub fn i32(&mut self, field: &str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.prim::<4>(field)?))
    }

    /// A `float64` (aligned to 8).
    pub fn f64(&mut self, field: &str) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.prim::<8>(field)?))
    }

    /// A sequence or string length; it must fit in the bytes left (`elem` bytes each), so a
    /// corrupt length never allocates.
    fn len(&mut self, field: &str, elem: usize) -> Result<usize, CdrError> {
        let at = self.offset();
        let n = self.u32(field)? as usize;
        // Elements of 8 bytes may be preceded by up to 7 bytes of padding.
        let need = n.saturating_mul(elem);
        if need > self.remaining() {
            return Err(CdrError {
                field: field.into(),
                offset: at,
                reason: format!(
                    "length {n} needs {need} bytes but only {} are left",
                    self.remaining()
                ),
            });
        }
        Ok(n)
    }

    /// A `string` (UTF-8, NUL-terminated; a zero length is read as the empty string).
    pub fn string(&mut self, field: &str) -> Result<String, CdrError> {
        let n = self.len(field, 1)?;
        if n == 0 {
            return Ok(String::new());
        }
        let at = self.offset();
        let s = self.take(n, field)?;
        let (body, last) = s.split_at(n - 1);
        if last != [0] {
            return Err(CdrError {
                field: field.into(),
                offset: at,
                reason: format!("a string of length {n} must end with a NUL byte"),
            });
        }
        String::from_utf8(body.to_vec()).map_err(|e| CdrError {
            field: field.into(),
            offset: at,
            reason: format!("not UTF-8: {e}"),
        })
    }

    /// A `sequence<uint8>` (borrowed).
    pub fn bytes(&mut self, field: &str) -> Result<&'a [u8], CdrError> {
        let n = self.len(field, 1)?;
        self.take(n, field)
    }

    /// A `sequence<float64>`.
    pub(crate) fn f64_seq(&mut self, field: &str) -> Result<Vec<f64>, CdrError> {
        let n = self.len(field, 8)?;
        (0..n).map(|i| self.f64(&format!("{field}[{i}]"))).collect()
    }

    /// A `float64[N]` fixed array.
    pub(crate) fn f64_array<const N: usize>(&mut self, field: &str) -> Result<[f64; N], CdrError> {
        let mut a = [0.0; N];
        for (i, v) in a.iter_mut().enumerate() {
            *v = self.f64(&format!("{field}[{i}]"))?;
        }
        Ok(a)
    }
}

/// Writes CDR (the inverse of [`CdrReader`]), for tests and tools that build ROS 2 logs.
#[derive(Clone, Debug)]
pub(crate) struct CdrWriter {
    buf: Vec<u8>,
    little: bool,
    max_align: usize,
}

impl CdrWriter {
    /// A writer of representation `kind` (0x0000, 0x0001, 0x0006 or 0x0007).
    pub fn new(kind: u16) -> Self {
        let (little, max_align) = match kind {
            0x0000 => (false, 8),
            0x0006 => (false, 4),
            0x0007 => (true, 4),
            _ => (true, 8),
        };
        let k = kind.to_be_bytes();
        Self {
            buf: vec![k[0], k[1], 0, 0],
            little,
            max_align,
        }
    }

    /// Plain little-endian CDR, what ROS 2 writes.
    pub fn le() -> Self {
        Self::new(0x0001)
    }

    fn align(&mut self, size: usize) {
        let a = size.min(self.max_align);
        while !(self.buf.len() - HEADER_LEN).is_multiple_of(a) {
            self.buf.push(0);
        }
    }

    fn prim<const N: usize>(&mut self, mut le: [u8; N]) -> &mut Self {
        self.align(N);
        if !self.little {
            le.reverse();
        }
        self.buf.extend_from_slice(&le);
        self
    }

    /// Appends a `uint8`.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    /// Appends a `bool` (one byte, 0 or 1).
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(v as u8)
    }

    /// Appends a `uint32` (aligned to 4).
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.prim(v.to_le_bytes())
    }

    /// Appends an `int32` (aligned to 4).
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.prim(v.to_le_bytes())
    }

    /// Appends a `float64` (aligned to 8).
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.prim(v.to_le_bytes())
    }

    /// Appends a string: length with the terminating NUL, the bytes, NUL.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// Appends a `uint8[]` sequence: length, then the bytes.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
        self
    }

    /// Appends a `float64[]` sequence: length, then the values.
    pub(crate) fn f64_seq(&mut self, v: &[f64]) -> &mut Self {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
        self
    }

    /// Appends a fixed-size `float64[N]` array (no length).
    pub(crate) fn f64_array(&mut self, v: &[f64]) -> &mut Self {
        for &x in v {
            self.f64(x);
        }
        self
    }

    /// The encoded message, encapsulation header included.
    pub fn finish(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn little_and_big_endian_round_trip_with_alignment() {
        for kind in [0x0000u16, 0x0001, 0x0006, 0x0007] {
            let mut w = CdrWriter::new(kind);
            w.u8(7)
                .f64(-1.5)
                .string("odom")
                .bool(true)
                .u32(0xdead_beef)
                .f64_seq(&[1.0, 2.0])
                .bytes(&[9, 8, 7])
                .i32(-3)
                .f64_array(&[0.25; 3]);
            let b = w.finish();
            let mut r = CdrReader::new(&b).unwrap();
            assert_eq!(r.little_endian(), kind & 1 == 1);
            assert_eq!(r.u8("a").unwrap(), 7);
            // The f64 after one byte sits at payload offset 8 (XCDR1) or 4 (XCDR2).
            let before = r.offset();
            assert_eq!(r.f64("b").unwrap(), -1.5);
            let want = if kind >= 6 { 4 + 4 + 8 } else { 4 + 8 + 8 };
            assert_eq!(r.offset(), want, "kind {kind:#x}, before {before}");
            assert_eq!(r.string("c").unwrap(), "odom");
            assert!(r.bool("d").unwrap());
            assert_eq!(r.u32("e").unwrap(), 0xdead_beef);
            assert_eq!(r.f64_seq("f").unwrap(), vec![1.0, 2.0]);
            assert_eq!(r.bytes("g").unwrap(), &[9, 8, 7]);
            assert_eq!(r.i32("h").unwrap(), -3);
            assert_eq!(r.f64_array::<3>("i").unwrap(), [0.25; 3]);
            assert_eq!(r.remaining(), 0);
        }
    }

    #[test]
    fn big_endian_bytes_are_big_endian() {
        let mut w = CdrWriter::new(0x0000);
        w.u32(1);
        assert_eq!(w.finish(), vec![0, 0, 0, 0, 0, 0, 0, 1]);
        // Hand-written little-endian: header 00 01 00 00, u8 5, 3 pad bytes, u32 2.
        let b = [0u8, 1, 0, 0, 5, 0xaa, 0xaa, 0xaa, 2, 0, 0, 0];
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u8("x").unwrap(), 5);
        assert_eq!(r.u32("y").unwrap(), 2);
    }

    #[test]
    fn malformed_input_is_an_error_naming_the_field() {
        let e = CdrReader::new(&[0, 1]).unwrap_err();
        assert!(e.to_string().contains("encapsulation header"), "{e}");
        let e = CdrReader::new(&[0, 3, 0, 0]).unwrap_err().to_string();
        assert!(e.contains("0x0003") && e.contains("parameter list"), "{e}");
        // Truncated u32.
        let b = [0u8, 1, 0, 0, 1, 2];
        let e = CdrReader::new(&b).unwrap().u32("height").unwrap_err();
        assert_eq!(e.field, "height");
        assert!(e.reason.contains("ends early"), "{e}");
        // A string length far beyond the message never allocates.
        let mut w = CdrWriter::le();
        w.u32(u32::MAX);
        let b = w.finish();
        let e = CdrReader::new(&b)
            .unwrap()
            .string("encoding")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("encoding") && e.contains("length 4294967295"),
            "{e}"
        );
        // No NUL terminator.
        let b = [0u8, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        let e = CdrReader::new(&b).unwrap().string("frame_id").unwrap_err();
        assert!(e.reason.contains("NUL"), "{e}");
        // Not UTF-8.
        let b = [0u8, 1, 0, 0, 2, 0, 0, 0, 0xff, 0];
        let e = CdrReader::new(&b).unwrap().string("format").unwrap_err();
        assert!(e.reason.contains("UTF-8"), "{e}");
        // A bool of 2.
        let b = [0u8, 1, 0, 0, 2];
        let e = CdrReader::new(&b).unwrap().bool("do_rectify").unwrap_err();
        assert!(e.reason.contains("0 or 1"), "{e}");
        // A float64 sequence whose count exceeds the bytes.
        let mut w = CdrWriter::le();
        w.u32(5).f64(1.0);
        let b = w.finish();
        let e = CdrReader::new(&b).unwrap().f64_seq("d").unwrap_err();
        assert!(e.reason.contains("length 5"), "{e}");
    }

    #[test]
    fn random_bytes_never_panic() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(15);
        for _ in 0..2000 {
            let n = rng.gen_range(0..64);
            let mut b: Vec<u8> = (0..n).map(|_| rng.gen()).collect();
            if b.len() >= 2 {
                b[0] = 0;
                b[1] = rng.gen_range(0..2);
            }
            if let Ok(mut r) = CdrReader::new(&b) {
                let _ = r.string("s");
                let _ = r.f64_seq("d");
                let _ = r.bytes("b");
                let _ = r.f64("f");
                let _ = r.bool("t");
            }
        }
    }
}
