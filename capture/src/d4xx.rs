//! RealSense D4xx frame metadata from the UVC metadata video node (`V4L2_META_FMT_UVC` /
//! `V4L2_META_FMT_D4XX`, the node next to the depth node of the same USB interface): a pure
//! parser over the buffer bytes, and a wrap-around extender for the device's 32-bit counters.
//!
//! # Layout (assumptions, with sources)
//!
//! A metadata buffer holds one or more blocks, each a `struct uvc_meta_buf` (Linux
//! `include/uapi/linux/uvcvideo.h`; kernel doc `metafmt-uvc.rst`), packed, host byte order
//! (little endian on every rig host):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | `ns`: host CLOCK_MONOTONIC at the start of the frame (ns) |
//! | 8 | 2 | `sof`: USB frame number |
//! | 10 | 1 | `length`: UVC payload header length, counting itself and `flags` |
//! | 11 | 1 | `flags`: UVC `bmHeaderInfo` (bit 2 PTS present, bit 3 SCR present) |
//! | 12 | 4 | PTS (device clock), if bit 2 |
//! | … | 6 | SCR: 4-byte STC + 2-byte SOF, if bit 3 |
//! | … | rest | vendor data, up to `10 + length` |
//!
//! The block is `10 + length` bytes long (UVC 1.5 §2.4.3.3 for the payload header).
//!
//! With `V4L2_META_FMT_D4XX` (kernel doc `metafmt-d4xx.rst`; librealsense `src/metadata.h`)
//! the vendor data is a list of Intel blocks, each `u32 id, u32 size` (size counts the 8
//! header bytes) then data. Dexrig reads the *Capture Timing* block, id `0x8000_0001`:
//!
//! | block offset | field |
//! |---|---|
//! | 8 | `u32` version |
//! | 12 | `u32` flags: bit 0 frame counter valid, bit 1 sensor timestamp valid |
//! | 16 | `u32` frame counter |
//! | 20 | `u32` sensor (optical) timestamp, µs, device clock: mid-exposure |
//!
//! D4xx firmware reports PTS in µs of the same device clock (librealsense treats it so). These
//! offsets come from the documents above, not from a captured buffer; the `#[ignore]`d
//! hardware test (`capture/tests/v4l_hardware.rs`) prints parsed values so a rig can confirm
//! them.
//!
//! Unverified assumption: the node is read in its default format. The `v4l` crate cannot set
//! a metadata format without `unsafe`, which this workspace forbids. The assumption is that
//! uvcvideo copies the whole payload header, vendor data included, in either format. If it
//! does not, the buffers carry no Capture Timing block, and the source falls back to the
//! kernel's frame sequence with the PTS as the timestamp.

/// Intel D4xx metadata block id: Capture Timing.
pub const D4XX_CAPTURE_TIMING_ID: u32 = 0x8000_0001;
/// UVC `bmHeaderInfo` bit: a PTS follows.
pub const UVC_FLAG_PTS: u8 = 1 << 2;
/// UVC `bmHeaderInfo` bit: an SCR follows.
pub const UVC_FLAG_SCR: u8 = 1 << 3;
/// Bytes of `struct uvc_meta_buf` before the UVC payload header (`ns` + `sof`).
const META_PREFIX: usize = 10;

/// What one metadata buffer says about its frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameMetadata {
    /// Host CLOCK_MONOTONIC at the start of the frame (ns), from the first block.
    pub host_ns: u64,
    /// UVC presentation time stamp (µs on D4xx, device clock), if present.
    pub pts_us: Option<u32>,
    /// The device's frame counter (Capture Timing block), if present and flagged valid.
    pub frame_counter: Option<u32>,
    /// Sensor (optical, mid-exposure) timestamp (µs, device clock), if present and valid.
    pub sensor_timestamp_us: Option<u32>,
}

impl FrameMetadata {
    /// The best device timestamp (µs, device clock): the sensor timestamp, else the PTS.
    pub fn device_timestamp_us(&self) -> Option<u32> {
        self.sensor_timestamp_us.or(self.pts_us)
    }
}

/// A metadata buffer that does not follow the layout above.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MetadataError {
    /// Shorter than one block header.
    #[error("metadata buffer of {len} bytes at offset {offset}: a block needs at least 12")]
    Short {
        /// Offset of the block.
        offset: usize,
        /// Bytes in the buffer.
        len: usize,
    },
    /// A UVC header length that is too small or runs past the buffer.
    #[error("metadata block at offset {offset}: UVC header length {length} (flags {flags:#04x}) does not fit the {len}-byte buffer")]
    HeaderLength {
        /// Offset of the block.
        offset: usize,
        /// The `length` byte.
        length: u8,
        /// The `flags` byte.
        flags: u8,
        /// Bytes in the buffer.
        len: usize,
    },
    /// An Intel block whose size is below 8 or runs past the vendor data.
    #[error("D4xx metadata block {id:#010x} at vendor offset {offset}: size {size} does not fit {avail} bytes")]
    VendorBlock {
        /// Block id.
        id: u32,
        /// Offset in the vendor data.
        offset: usize,
        /// Declared size.
        size: u32,
        /// Bytes left.
        avail: usize,
    },
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    b.get(at..at + 2)
        .and_then(|s| s.try_into().ok())
        .map(u16::from_le_bytes)
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at + 4)
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at + 8)
        .and_then(|s| s.try_into().ok())
        .map(u64::from_le_bytes)
}

/// Parses the Intel blocks of one UVC header's vendor data into `out` (first values win).
fn parse_vendor(v: &[u8], out: &mut FrameMetadata) -> Result<(), MetadataError> {
    let mut at = 0;
    while at + 8 <= v.len() {
        let (Some(id), Some(size)) = (u32_at(v, at), u32_at(v, at + 4)) else {
            break;
        };
        let avail = v.len() - at;
        let sz = size as usize;
        if sz < 8 || sz > avail {
            return Err(MetadataError::VendorBlock {
                id,
                offset: at,
                size,
                avail,
            });
        }
        let block = &v[at..at + sz];
        if id == D4XX_CAPTURE_TIMING_ID {
            let flags = u32_at(block, 12).unwrap_or(0);
            if flags & 1 != 0 && out.frame_counter.is_none() {
                out.frame_counter = u32_at(block, 16);
            }
            if flags & 2 != 0 && out.sensor_timestamp_us.is_none() {
                out.sensor_timestamp_us = u32_at(block, 20);
            }
        }
        at += sz;
    }
    Ok(())
}

/// Parses one metadata buffer (its `bytesused` bytes): every `uvc_meta_buf` block, taking the
/// host time of the first, the first PTS, and the first Capture Timing values. A plain UVC
/// buffer (no vendor data) gives only `host_ns` and `pts_us`.
///
/// # Errors
/// A buffer shorter than a block header, a UVC header length that does not fit, or an Intel
/// block whose size does not fit.
pub fn parse_metadata(buf: &[u8]) -> Result<FrameMetadata, MetadataError> {
    let mut out = FrameMetadata::default();
    let mut at = 0;
    let mut first = true;
    while first || at < buf.len() {
        let (Some(ns), Some(_sof), Some(length), Some(flags)) = (
            u64_at(buf, at),
            u16_at(buf, at + 8),
            buf.get(at + META_PREFIX).copied(),
            buf.get(at + META_PREFIX + 1).copied(),
        ) else {
            return Err(MetadataError::Short {
                offset: at,
                len: buf.len(),
            });
        };
        let end = at + META_PREFIX + length as usize;
        let mut p = at + META_PREFIX + 2;
        if flags & UVC_FLAG_PTS != 0 {
            p += 4;
        }
        if flags & UVC_FLAG_SCR != 0 {
            p += 6;
        }
        if length < 2 || end > buf.len() || p > end {
            return Err(MetadataError::HeaderLength {
                offset: at,
                length,
                flags,
                len: buf.len(),
            });
        }
        if first {
            out.host_ns = ns;
        }
        if flags & UVC_FLAG_PTS != 0 && out.pts_us.is_none() {
            out.pts_us = u32_at(buf, at + META_PREFIX + 2);
        }
        parse_vendor(&buf[p..end], &mut out)?;
        at = end;
        first = false;
    }
    Ok(out)
}

/// Extends a wrapping 32-bit device counter (frame counter; µs timestamp, which wraps every
/// 71.6 min) to 64 bits. A drop of more than half the range is a wrap; a smaller drop (a
/// device reset) is passed through without adding a wrap.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unwrap32 {
    last: Option<u32>,
    wraps: u64,
}

impl Unwrap32 {
    /// The 64-bit value of `v`.
    pub fn extend(&mut self, v: u32) -> u64 {
        if let Some(last) = self.last {
            if v < last && last - v > u32::MAX / 2 {
                self.wraps += 1;
            }
        }
        self.last = Some(v);
        (self.wraps << 32) | u64::from(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One `uvc_meta_buf` block: `ns`, `sof`, then a UVC header with optional PTS/SCR and
    /// `vendor` bytes.
    fn block(ns: u64, pts: Option<u32>, scr: bool, vendor: &[u8]) -> Vec<u8> {
        let mut b = ns.to_le_bytes().to_vec();
        b.extend_from_slice(&7u16.to_le_bytes());
        let mut flags = 0x01 | 0x02; // FID, EOF
        let mut hdr = Vec::new();
        if let Some(p) = pts {
            flags |= UVC_FLAG_PTS;
            hdr.extend_from_slice(&p.to_le_bytes());
        }
        if scr {
            flags |= UVC_FLAG_SCR;
            hdr.extend_from_slice(&0xDEAD_BEEFu32.to_le_bytes());
            hdr.extend_from_slice(&0x0123u16.to_le_bytes());
        }
        hdr.extend_from_slice(vendor);
        b.push(u8::try_from(2 + hdr.len()).unwrap());
        b.push(flags);
        b.extend_from_slice(&hdr);
        b
    }

    fn intel(id: u32, words: &[u32]) -> Vec<u8> {
        let mut b = id.to_le_bytes().to_vec();
        b.extend_from_slice(&u32::try_from(8 + 4 * words.len()).unwrap().to_le_bytes());
        for w in words {
            b.extend_from_slice(&w.to_le_bytes());
        }
        b
    }

    fn timing(flags: u32, counter: u32, ts: u32) -> Vec<u8> {
        // version, flags, counter, optical time, readout, exposure, interval, latency
        intel(
            D4XX_CAPTURE_TIMING_ID,
            &[3, flags, counter, ts, 11, 22, 33_333, 44],
        )
    }

    #[test]
    fn d4xx_buffer_gives_counter_and_sensor_time() {
        let mut vendor = intel(0x8000_0000, &[1, 2, 3, 4, 5]); // Depth Control first
        vendor.extend(timing(0b11, 4242, 9_000_123));
        let buf = block(123_456_789, Some(9_000_000), true, &vendor);
        let m = parse_metadata(&buf).unwrap();
        assert_eq!(m.host_ns, 123_456_789);
        assert_eq!(m.pts_us, Some(9_000_000));
        assert_eq!(m.frame_counter, Some(4242));
        assert_eq!(m.sensor_timestamp_us, Some(9_000_123));
        assert_eq!(m.device_timestamp_us(), Some(9_000_123));
    }

    #[test]
    fn invalid_flags_and_plain_uvc_fall_back() {
        // Counter valid, timestamp not: the PTS is the device time.
        let buf = block(5, Some(777), false, &timing(0b01, 9, 123));
        let m = parse_metadata(&buf).unwrap();
        assert_eq!((m.frame_counter, m.sensor_timestamp_us), (Some(9), None));
        assert_eq!(m.device_timestamp_us(), Some(777));
        // V4L2_META_FMT_UVC: no vendor data at all.
        let m = parse_metadata(&block(5, Some(777), true, &[])).unwrap();
        assert_eq!(m.frame_counter, None);
        assert_eq!(m.pts_us, Some(777));
        // No PTS either.
        let m = parse_metadata(&block(5, None, false, &[])).unwrap();
        assert_eq!(m.device_timestamp_us(), None);
    }

    #[test]
    fn several_blocks_first_values_win() {
        let mut buf = block(1, None, true, &[]);
        buf.extend(block(2, Some(50), false, &timing(0b11, 10, 60)));
        buf.extend(block(3, Some(70), false, &timing(0b11, 11, 80)));
        let m = parse_metadata(&buf).unwrap();
        assert_eq!(m.host_ns, 1);
        assert_eq!(m.pts_us, Some(50));
        assert_eq!(m.frame_counter, Some(10));
        assert_eq!(m.sensor_timestamp_us, Some(60));
    }

    #[test]
    fn malformed_buffers_are_errors_not_panics() {
        assert!(matches!(
            parse_metadata(&[0; 5]),
            Err(MetadataError::Short { .. })
        ));
        let good = block(1, Some(2), true, &timing(0b11, 3, 4));
        // Truncated anywhere: an error, never a panic.
        for cut in 0..good.len() {
            assert!(parse_metadata(&good[..cut]).is_err(), "cut at {cut}");
        }
        // Header length too small for the PTS its flags announce.
        let mut bad = good.clone();
        bad[10] = 3;
        assert!(matches!(
            parse_metadata(&bad),
            Err(MetadataError::HeaderLength { length: 3, .. })
        ));
        // Intel block size 0 (would loop forever) and a size past the end.
        let mut v = timing(0b11, 3, 4);
        v[4..8].copy_from_slice(&0u32.to_le_bytes());
        assert!(matches!(
            parse_metadata(&block(1, None, false, &v)),
            Err(MetadataError::VendorBlock { size: 0, .. })
        ));
        v[4..8].copy_from_slice(&400u32.to_le_bytes());
        assert!(matches!(
            parse_metadata(&block(1, None, false, &v)),
            Err(MetadataError::VendorBlock { size: 400, .. })
        ));
    }

    #[test]
    fn counters_unwrap_past_32_bits() {
        let mut u = Unwrap32::default();
        assert_eq!(u.extend(u32::MAX - 1), u64::from(u32::MAX - 1));
        assert_eq!(u.extend(u32::MAX), u64::from(u32::MAX));
        assert_eq!(u.extend(0), 1 << 32);
        assert_eq!(u.extend(5), (1 << 32) + 5);
        // A small step back (device reset) is not a wrap.
        assert_eq!(u.extend(2), (1 << 32) + 2);
    }
}
