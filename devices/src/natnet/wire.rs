//! Little-endian byte reader and writer for NatNet packets; the reader bounds every count
//! by the bytes that remain, so a hostile length never drives an allocation.

use super::error::NatNetError;

/// Longest name NatNet allows (`MAX_NAMELENGTH` of the NatNet SDK), terminator included.
pub const MAX_NAME_LENGTH: usize = 256;

/// A cursor over one packet's payload.
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub(crate) fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], NatNetError> {
        if self.remaining() < n {
            return Err(NatNetError::Truncated {
                what,
                offset: self.pos,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], NatNetError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, NatNetError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn i32(&mut self, what: &'static str) -> Result<i32, NatNetError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, NatNetError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn f32(&mut self, what: &'static str) -> Result<f32, NatNetError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn f64(&mut self, what: &'static str) -> Result<f64, NatNetError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn vec3(&mut self, what: &'static str) -> Result<[f32; 3], NatNetError> {
        Ok([self.f32(what)?, self.f32(what)?, self.f32(what)?])
    }

    /// A count of items each at least `min_item_bytes` long, refused when the remaining
    /// bytes cannot hold that many (so it is safe to allocate).
    pub(crate) fn count(
        &mut self,
        what: &'static str,
        min_item_bytes: usize,
    ) -> Result<usize, NatNetError> {
        let offset = self.pos;
        let n = self.i32(what)?;
        let n = usize::try_from(n).map_err(|_| NatNetError::BadCount {
            what,
            count: i64::from(n),
            offset,
        })?;
        if n.saturating_mul(min_item_bytes.max(1)) > self.remaining() {
            return Err(NatNetError::BadCount {
                what,
                count: n as i64,
                offset,
            });
        }
        Ok(n)
    }

    /// A NUL-terminated name of at most [`MAX_NAME_LENGTH`] bytes.
    pub(crate) fn cstring(&mut self, what: &'static str) -> Result<String, NatNetError> {
        let offset = self.pos;
        let window = &self.buf[self.pos..self.buf.len().min(self.pos + MAX_NAME_LENGTH)];
        let len = window
            .iter()
            .position(|&b| b == 0)
            .ok_or(NatNetError::BadString { what, offset })?;
        let s = std::str::from_utf8(&window[..len])
            .map_err(|_| NatNetError::BadString { what, offset })?
            .to_owned();
        self.pos += len + 1;
        Ok(s)
    }

    /// A fixed-size, NUL-padded name field.
    pub(crate) fn fixed_string(
        &mut self,
        n: usize,
        what: &'static str,
    ) -> Result<String, NatNetError> {
        let offset = self.pos;
        let field = self.take(n, what)?;
        let len = field.iter().position(|&b| b == 0).unwrap_or(n);
        std::str::from_utf8(&field[..len])
            .map(str::to_owned)
            .map_err(|_| NatNetError::BadString { what, offset })
    }
}

/// Appends little-endian values to a packet under construction.
pub(crate) struct Writer<'a> {
    pub(crate) out: &'a mut Vec<u8>,
}

impl Writer<'_> {
    pub(crate) fn u16(&mut self, v: u16) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn i32(&mut self, v: i32) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn u32(&mut self, v: u32) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f32(&mut self, v: f32) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f64(&mut self, v: f64) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn vec3(&mut self, v: &[f32; 3]) {
        v.iter().for_each(|&x| self.f32(x));
    }
    /// A count written as NatNet's `int`; refused beyond `i32::MAX`.
    pub(crate) fn count(&mut self, n: usize, what: &'static str) -> Result<(), NatNetError> {
        let n = i32::try_from(n).map_err(|_| NatNetError::TooLarge(what))?;
        self.i32(n);
        Ok(())
    }
    /// A NUL-terminated name; refused when longer than NatNet allows.
    pub(crate) fn cstring(&mut self, s: &str, what: &'static str) -> Result<(), NatNetError> {
        if s.len() >= MAX_NAME_LENGTH || s.as_bytes().contains(&0) {
            return Err(NatNetError::TooLarge(what));
        }
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
        Ok(())
    }
    /// A fixed-size, NUL-padded name field (room for the terminator kept).
    pub(crate) fn fixed_string(
        &mut self,
        s: &str,
        n: usize,
        what: &'static str,
    ) -> Result<(), NatNetError> {
        if s.len() >= n || s.as_bytes().contains(&0) {
            return Err(NatNetError::TooLarge(what));
        }
        self.out.extend_from_slice(s.as_bytes());
        self.out.resize(self.out.len() + n - s.len(), 0);
        Ok(())
    }
}
