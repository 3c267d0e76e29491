//! CDR as ROS 2 puts it on the wire (OMG XCDR version 1, "plain CDR").
//!
//! ```text
//! byte 0    1    2    3    4 ...
//!      ┌────┬────┬────┬────┬──────────────────────────────────────────────┐
//!      │ 00 │ 01 │ 00 │ 00 │ fields, each aligned to its size (1,2,4,8)   │
//!      └────┴────┴────┴────┴──────────────────────────────────────────────┘
//!      representation id   options            alignment counts from byte 4
//!      00 01 = CDR_LE, 00 00 = CDR_BE
//! ```
//!
//! A `string` is a `u32` length that counts the terminating NUL, the bytes, then the NUL.
//! A fixed-size array (`float64[36]`) is its elements with no length. Structures add no
//! padding of their own: a nested field is aligned like the primitive it starts with.
//! [`Writer`] writes little-endian; [`Reader`] reads both byte orders.

/// The encapsulation header of little-endian CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// The encapsulation header of big-endian CDR.
pub const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Why bytes are not a valid CDR message of the expected type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CdrError {
    /// Fewer than 4 bytes: no encapsulation header.
    #[error("{len} bytes: a CDR message starts with a 4-byte encapsulation header (00 01 00 00 for little-endian)")]
    NoHeader {
        /// Bytes given.
        len: usize,
    },
    /// The representation is not plain CDR.
    #[error("encapsulation {id:02x} {id2:02x}: only plain CDR (00 01 little-endian, 00 00 big-endian) is supported; XCDR2 and parameter lists are not")]
    Encapsulation {
        /// First byte of the representation id.
        id: u8,
        /// Second byte.
        id2: u8,
    },
    /// The message ends before a field.
    #[error("{type_name}: the message ends inside field {field} (needs {need} bytes at offset {offset}, has {len})")]
    Truncated {
        /// The message type.
        type_name: &'static str,
        /// The field being read.
        field: &'static str,
        /// Offset of the field in the payload (after the header).
        offset: usize,
        /// Bytes it needs.
        need: usize,
        /// Payload bytes there are.
        len: usize,
    },
    /// A string is malformed.
    #[error("{type_name}: string {field} at offset {offset}: {problem}")]
    BadString {
        /// The message type.
        type_name: &'static str,
        /// The field.
        field: &'static str,
        /// Offset of its length in the payload.
        offset: usize,
        /// What is wrong.
        problem: &'static str,
    },
    /// A field holds a value its type does not allow (a `nanosec` of 10⁹ or more).
    #[error("{type_name}: field {field} at offset {offset} is out of range")]
    OutOfRange {
        /// The message type.
        type_name: &'static str,
        /// The field.
        field: &'static str,
        /// Its offset in the payload.
        offset: usize,
    },
    /// Bytes are left after the last field (beyond the at most 3 bytes of padding DDS adds).
    #[error("{type_name}: {extra} bytes after the last field; is this really a {type_name}?")]
    Trailing {
        /// The message type.
        type_name: &'static str,
        /// Bytes left.
        extra: usize,
    },
}

/// Writes one CDR message (little-endian). Start with [`Writer::new`], finish with
/// [`Writer::finish`].
#[derive(Debug, Clone)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Default for Writer {
    fn default() -> Self {
        Self::new()
    }
}

impl Writer {
    /// A message holding only the encapsulation header `00 01 00 00`.
    pub fn new() -> Self {
        let mut buf = Vec::with_capacity(128);
        buf.extend_from_slice(&CDR_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        while (self.buf.len() - 4) % n != 0 {
            self.buf.push(0);
        }
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `string`: length with the NUL, the bytes, the NUL. A NUL inside `s` ends the
    /// string for a C reader; callers pass names without one.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// The bytes written.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads one CDR message of type `type_name`, checking every length before it reads.
#[derive(Debug, Clone)]
pub struct Reader<'a> {
    payload: &'a [u8],
    pos: usize,
    little_endian: bool,
    type_name: &'static str,
}

impl<'a> Reader<'a> {
    /// Checks the encapsulation header of `bytes`.
    pub fn new(bytes: &'a [u8], type_name: &'static str) -> Result<Self, CdrError> {
        let Some((head, payload)) = bytes.split_first_chunk::<4>() else {
            return Err(CdrError::NoHeader { len: bytes.len() });
        };
        let little_endian = match (head[0], head[1]) {
            (0x00, 0x01) => true,
            (0x00, 0x00) => false,
            (id, id2) => return Err(CdrError::Encapsulation { id, id2 }),
        };
        Ok(Self {
            payload,
            pos: 0,
            little_endian,
            type_name,
        })
    }

    fn take<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], CdrError> {
        let start = self.pos.next_multiple_of(N);
        let chunk = start
            .checked_add(N)
            .and_then(|end| self.payload.get(start..end))
            .ok_or(CdrError::Truncated {
                type_name: self.type_name,
                field,
                offset: start,
                need: N,
                len: self.payload.len(),
            })?;
        let mut out = [0u8; N];
        out.copy_from_slice(chunk);
        self.pos = start + N;
        Ok(out)
    }

    /// The payload offset of the next byte to read.
    pub fn offset(&self) -> usize {
        self.pos
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        let b = self.take::<4>(field)?;
        Ok(if self.little_endian {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    /// An `int32`.
    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        let b = self.take::<4>(field)?;
        Ok(if self.little_endian {
            i32::from_le_bytes(b)
        } else {
            i32::from_be_bytes(b)
        })
    }

    /// A `float64`.
    pub fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        let b = self.take::<8>(field)?;
        Ok(if self.little_endian {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    /// A `string` (UTF-8, NUL-terminated, the length counting the NUL).
    pub fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let offset = self.pos.next_multiple_of(4);
        let len = self.u32(field)? as usize;
        let bad = |problem| CdrError::BadString {
            type_name: self.type_name,
            field,
            offset,
            problem,
        };
        if len == 0 {
            return Err(bad("length 0 (a CDR string counts its terminating NUL)"));
        }
        let bytes = self
            .payload
            .get(self.pos..)
            .and_then(|rest| rest.get(..len))
            .ok_or_else(|| bad("its length runs past the end of the message"))?;
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(bad("no terminating NUL"));
        }
        if text.contains(&0) {
            return Err(bad("a NUL inside the string"));
        }
        let s = std::str::from_utf8(text).map_err(|_| bad("not UTF-8"))?;
        self.pos += len;
        Ok(s.to_string())
    }

    /// Checks that nothing but padding (at most 3 bytes) follows the last field.
    pub fn finish(self) -> Result<(), CdrError> {
        let extra = self.payload.len() - self.pos;
        if extra > 3 {
            return Err(CdrError::Trailing {
                type_name: self.type_name,
                extra,
            });
        }
        Ok(())
    }
}
