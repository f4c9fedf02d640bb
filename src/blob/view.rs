//! [`View`]: blob bytes seen through the field map ([`super::field`]), for reading (any `AsRef<[u8]>`) and for
//! the writers (`AsMut<[u8]>`).

use super::field::{self, config as cf, entry, item, Field};
use super::{crc32, data_offset, ModelError, TensorId, FORMAT_VERSION, HEADER_LEN, MAGIC};
use crate::config::{Config, BLOCKS, MAX_INTERVALS};

/// The bytes of a blob, addressed by field. Reads are lenient: a field past the end of the bytes reads as `None`
/// (or 0 where the accessor returns a plain number), so a truncated or damaged blob can still be shown.
#[derive(Clone, Copy, Debug)]
pub struct View<T> {
    buf: T,
}

/// One entry of the tensor table (exactly [`entry::SIZE`] bytes).
#[derive(Clone, Copy, Debug)]
pub struct Entry<'a> {
    b: &'a [u8],
}

fn word(b: &[u8], f: Field) -> Option<u32> {
    b.get(f)?.first_chunk::<4>().map(|c| u32::from_le_bytes(*c))
}

impl<T: AsRef<[u8]>> View<T> {
    /// A view of any bytes, checked for nothing: every accessor is total.
    pub const fn new_unchecked(buf: T) -> View<T> {
        View { buf }
    }

    /// A view of a blob whose header is sound: at least [`HEADER_LEN`] bytes, the magic, this build's format
    /// version, the recorded length equal to the bytes given, and the checksum. [`super::Model::from_bytes`]
    /// checks the rest (config, table, tensors, padding).
    pub fn new_checked(buf: T) -> Result<View<T>, ModelError> {
        let v = View::new_unchecked(buf);
        let len = v.bytes().len();
        if len < HEADER_LEN {
            return Err(ModelError::TooShort { len });
        }
        if !v.magic_ok() {
            return Err(ModelError::BadMagic);
        }
        if v.version() != FORMAT_VERSION {
            return Err(ModelError::Version { found: v.version() });
        }
        let header = v.length() as usize;
        if header != len {
            return Err(ModelError::Length { header, actual: len });
        }
        let (stored, computed) = (v.crc_stored(), v.crc_computed());
        if stored != computed {
            return Err(ModelError::Checksum { stored, computed });
        }
        Ok(v)
    }

    /// All the bytes.
    pub fn bytes(&self) -> &[u8] {
        self.buf.as_ref()
    }

    /// The little-endian `u32` at `f`.
    pub fn u32(&self, f: Field) -> Option<u32> {
        word(self.bytes(), f)
    }

    /// The little-endian `f32` at `f`.
    pub fn f32(&self, f: Field) -> Option<f32> {
        self.u32(f).map(f32::from_bits)
    }

    fn u32_or_0(&self, f: Field) -> u32 {
        self.u32(f).unwrap_or(0)
    }

    /// The magic bytes are `TPCNBLOB`.
    pub fn magic_ok(&self) -> bool {
        self.bytes().get(field::MAGIC) == Some(&MAGIC[..])
    }
    /// Format version.
    pub fn version(&self) -> u32 {
        self.u32_or_0(field::VERSION)
    }
    /// Total length the header records.
    pub fn length(&self) -> u32 {
        self.u32_or_0(field::LENGTH)
    }
    /// The stored CRC-32.
    pub fn crc_stored(&self) -> u32 {
        self.u32_or_0(field::CRC)
    }
    /// The CRC-32 of the bytes it covers, as they are.
    pub fn crc_computed(&self) -> u32 {
        crc32(self.bytes().get(field::CRC.end..).unwrap_or(&[]))
    }
    /// Offset of the tensor table.
    pub fn table(&self) -> usize {
        self.u32_or_0(field::TABLE) as usize
    }
    /// Number of tensors the header records.
    pub fn count(&self) -> usize {
        self.u32_or_0(field::COUNT) as usize
    }
    /// Offset of the data section.
    pub fn data(&self) -> usize {
        self.u32_or_0(field::DATA) as usize
    }
    /// Number of blocks the config records.
    pub fn n_blocks(&self) -> u32 {
        self.u32_or_0(cf::N_BLOCKS)
    }

    /// The config as stored (not validated; `n_intervals` as recorded, even out of range), `None` if the header
    /// is incomplete.
    pub fn config(&self) -> Option<Config> {
        let u = |f: Field| self.u32(f).map(|v| v as usize);
        let mut c = Config {
            version: self.u32(cf::VERSION)?,
            in_features: u(cf::IN_FEATURES)?,
            width: u(cf::WIDTH)?,
            bottleneck: u(cf::BOTTLENECK)?,
            temporal: u(cf::TEMPORAL)?,
            head: u(cf::HEAD)?,
            radii: [0.0; BLOCKS],
            voxel_sizes: [0.0; BLOCKS],
            nsample: u(cf::NSAMPLE)?,
            intervals: [0; MAX_INTERVALS],
            n_intervals: u(cf::N_INTERVALS)?,
            modes: u(cf::MODES)?,
            horizon: u(cf::HORIZON)?,
            history: u(cf::HISTORY)?,
            crop: self.f32(cf::CROP)?,
            head_history: self.u32(cf::HEAD_HISTORY)? != 0,
            mode_scores: self.u32(cf::MODE_SCORES)? != 0,
        };
        for (k, r) in c.radii.iter_mut().enumerate() {
            *r = self.f32(item(cf::RADII, k))?;
        }
        for (k, s) in c.voxel_sizes.iter_mut().enumerate() {
            *s = self.f32(item(cf::VOXEL_SIZES, k))?;
        }
        for (k, t) in c.intervals.iter_mut().enumerate() {
            *t = self.u32(item(cf::INTERVALS, k))?;
        }
        Some(c)
    }

    /// Entry `e` of the tensor table at [`View::table`], `None` if it lies past the bytes.
    pub fn entry(&self, e: usize) -> Option<Entry<'_>> {
        let at = self.table().checked_add(e.checked_mul(entry::SIZE)?)?;
        self.bytes().get(at..at.checked_add(entry::SIZE)?).map(|b| Entry { b })
    }
}

impl Entry<'_> {
    fn word(&self, f: Field) -> usize {
        word(self.b, f).unwrap_or(0) as usize
    }
    /// Tensor id.
    pub fn id(&self) -> TensorId {
        TensorId(self.b.get(entry::ID).and_then(|b| b.first_chunk::<2>()).map_or(u16::MAX, |c| u16::from_le_bytes(*c)))
    }
    /// Dtype code ([`field::dtype`]).
    pub fn dtype_code(&self) -> u8 {
        self.b.get(entry::DTYPE).copied().unwrap_or(u8::MAX)
    }
    /// Rank as stored.
    pub fn rank(&self) -> usize {
        self.b.get(entry::RANK).copied().unwrap_or(0) as usize
    }
    /// The three stored dimensions.
    pub fn dims(&self) -> [usize; 3] {
        core::array::from_fn(|k| self.word(item(entry::SHAPE, k)))
    }
    /// Offset of the data.
    pub fn offset(&self) -> usize {
        self.word(entry::OFFSET)
    }
    /// Bytes of the data.
    pub fn length(&self) -> usize {
        self.word(entry::LENGTH)
    }
    /// Offset of the quantization record (0: none).
    pub fn q_offset(&self) -> usize {
        self.word(entry::Q_OFFSET)
    }
    /// Bytes of the quantization record (0: none).
    pub fn q_length(&self) -> usize {
        self.word(entry::Q_LENGTH)
    }
}

/// What one table entry records (the writers' side of [`Entry`]).
pub(crate) struct EntryRepr {
    pub id: TensorId,
    pub dtype: u8,
    pub rank: usize,
    pub dims: [usize; 3],
    pub offset: usize,
    pub length: usize,
    /// Offset and length of the quantization record (int8 weights).
    pub record: Option<(usize, usize)>,
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> View<T> {
    /// All the bytes, for writing.
    pub(crate) fn bytes_mut(&mut self) -> &mut [u8] {
        self.buf.as_mut()
    }

    /// Writes `v` at `f` (nothing if `f` lies past the bytes or `v` does not fit it).
    pub(crate) fn put(&mut self, f: Field, v: &[u8]) {
        if let Some(d) = self.buf.as_mut().get_mut(f) {
            if d.len() == v.len() {
                d.copy_from_slice(v);
            }
        }
    }

    /// Writes `v` little-endian at the 4-byte field `f`.
    pub(crate) fn put_u32(&mut self, f: Field, v: u32) {
        self.put(f, &v.to_le_bytes());
    }

    fn put_usize(&mut self, f: Field, v: usize) {
        self.put_u32(f, v as u32);
    }

    /// Zeroes the bytes and writes the fixed header and config for `count` tensors and `total` bytes (the table
    /// and the data follow); `act_bits` 0 for a float blob.
    pub(crate) fn emit_header(&mut self, cfg: &Config, count: usize, total: usize, act_bits: u32) {
        self.buf.as_mut().fill(0);
        self.put(field::MAGIC, &MAGIC);
        self.put_u32(field::VERSION, FORMAT_VERSION);
        self.put_usize(field::LENGTH, total);
        self.put_usize(field::TABLE, HEADER_LEN);
        self.put_usize(field::COUNT, count);
        self.put_usize(field::DATA, data_offset(count));
        self.put_u32(cf::VERSION, cfg.version);
        self.put_usize(cf::IN_FEATURES, cfg.in_features);
        self.put_usize(cf::WIDTH, cfg.width);
        self.put_usize(cf::BOTTLENECK, cfg.bottleneck);
        self.put_usize(cf::TEMPORAL, cfg.temporal);
        self.put_usize(cf::HEAD, cfg.head);
        self.put_usize(cf::NSAMPLE, cfg.nsample);
        self.put_usize(cf::MODES, cfg.modes);
        self.put_usize(cf::HORIZON, cfg.horizon);
        self.put_usize(cf::HISTORY, cfg.history);
        self.put(cf::CROP, &cfg.crop.to_le_bytes());
        self.put_usize(cf::N_BLOCKS, BLOCKS);
        for k in 0..BLOCKS {
            self.put(item(cf::RADII, k), &cfg.radii.get(k).copied().unwrap_or(0.0).to_le_bytes());
            self.put(item(cf::VOXEL_SIZES, k), &cfg.voxel_sizes.get(k).copied().unwrap_or(0.0).to_le_bytes());
        }
        self.put_u32(cf::HEAD_HISTORY, cfg.head_history as u32);
        self.put_u32(cf::MODE_SCORES, cfg.mode_scores as u32);
        self.put_u32(cf::ACT_BITS, act_bits);
        self.put_usize(cf::N_INTERVALS, cfg.n_intervals);
        for (k, t) in cfg.intervals.iter().enumerate() {
            self.put_u32(item(cf::INTERVALS, k), *t);
        }
    }

    /// Writes table entry `e` (the table at [`HEADER_LEN`], as [`View::emit_header`] records).
    pub(crate) fn emit_entry(&mut self, e: usize, r: &EntryRepr) {
        let at = |f: Field| field::at(HEADER_LEN + e * entry::SIZE, f);
        let byte = |o: usize| at(o..o + 1);
        self.put(at(entry::ID), &r.id.0.to_le_bytes());
        self.put(byte(entry::DTYPE), &[r.dtype]);
        self.put(byte(entry::RANK), &[r.rank as u8]);
        for (k, d) in r.dims.iter().enumerate() {
            self.put_usize(at(item(entry::SHAPE, k)), *d);
        }
        self.put_usize(at(entry::OFFSET), r.offset);
        self.put_usize(at(entry::LENGTH), r.length);
        if let Some((q_offset, q_length)) = r.record {
            self.put_usize(at(entry::Q_OFFSET), q_offset);
            self.put_usize(at(entry::Q_LENGTH), q_length);
        }
    }

    /// Computes and stores the checksum: the last step of a writer.
    pub(crate) fn emit_crc(&mut self) {
        let crc = self.crc_computed();
        self.put_u32(field::CRC, crc);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::indexing_slicing)]
mod tests {
    use super::*;

    #[test]
    fn the_lenient_view_reads_any_bytes() {
        for len in [0, 7, 8, 20, 100, HEADER_LEN, HEADER_LEN + 5] {
            let b = [0xA5u8; 200];
            let v = View::new_unchecked(&b[..len]);
            let _ = (v.magic_ok(), v.version(), v.length(), v.crc_stored(), v.crc_computed(), v.config());
            assert_eq!(v.config().is_some(), len >= HEADER_LEN);
            assert!(v.entry(0).is_none(), "the table offset 0xA5A5A5A5 lies past {len} bytes");
        }
    }

    #[test]
    fn the_checked_view_checks_the_header_in_order() {
        let mut b = [0u8; HEADER_LEN];
        assert_eq!(View::new_checked(&b[..10]).unwrap_err(), ModelError::TooShort { len: 10 });
        assert_eq!(View::new_checked(&b[..]).unwrap_err(), ModelError::BadMagic);
        b[field::MAGIC].copy_from_slice(&MAGIC);
        assert_eq!(View::new_checked(&b[..]).unwrap_err(), ModelError::Version { found: 0 });
        b[field::VERSION].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        let e = ModelError::Length { header: 0, actual: HEADER_LEN };
        assert_eq!(View::new_checked(&b[..]).unwrap_err(), e);
        b[field::LENGTH].copy_from_slice(&(HEADER_LEN as u32).to_le_bytes());
        assert!(matches!(View::new_checked(&b[..]).unwrap_err(), ModelError::Checksum { stored: 0, .. }));
        let mut v = View::new_unchecked(&mut b[..]);
        v.emit_crc();
        assert!(View::new_checked(&b[..]).is_ok());
    }
}
