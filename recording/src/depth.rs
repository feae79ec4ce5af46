//! The one encode/decode pair of a recorded depth frame: `foxglove.RawImage`, encoding
//! `16UC1` (little-endian u16 counts, `step = width · 2`), `timestamp` the frame set's capture
//! time (ns since the Unix epoch), `frame_id` `cam/<serial>`. The writer (the daemon's
//! recorder) and every reader (`dexrig fit`, `dexrig eval`, the capture replay source) go
//! through it.

use foxglove::schemas::{RawImage, Timestamp};
use foxglove::Decode;

/// Why a message is not a depth frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    /// Not a protobuf `foxglove.RawImage`.
    #[error("not a foxglove.RawImage: {0}")]
    Decode(String),
    /// Another pixel encoding.
    #[error("encoding '{0}'; depth must be 16UC1 (little-endian u16)")]
    Encoding(String),
    /// Another size than expected.
    #[error("{got_w}x{got_h}; the calibration is {want_w}x{want_h}")]
    Size {
        /// The image's width (px).
        got_w: u32,
        /// The image's height (px).
        got_h: u32,
        /// The expected width (px).
        want_w: u32,
        /// The expected height (px).
        want_h: u32,
    },
    /// A row stride or byte count that does not fit the size.
    #[error(
        "{width}x{height} with step {step} bytes and {bytes} bytes of data; expected step width×2 = {} and width×height×2 = {} bytes",
        u64::from(*.width) * 2,
        u64::from(*.width) * u64::from(*.height) * 2
    )]
    Layout {
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// Row stride (bytes).
        step: u32,
        /// Bytes of pixel data.
        bytes: usize,
    },
}

/// A decoded depth frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Depth {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// The frame set's capture time (ns since the Unix epoch), when the image has one.
    pub timestamp_ns: Option<u64>,
    /// Row-major depth counts (the camera's depth unit; 0 = no depth).
    pub depth: Vec<u16>,
}

/// The recorded image of one depth frame (`width × height` counts, row-major) of camera
/// `serial`, captured at `unix_ns`.
pub fn encode(serial: &str, width: u32, height: u32, depth: &[u16], unix_ns: u64) -> RawImage {
    let mut data = vec![0u8; depth.len() * 2];
    for (b, d) in data.chunks_exact_mut(2).zip(depth) {
        b.copy_from_slice(&d.to_le_bytes());
    }
    RawImage {
        timestamp: Some(Timestamp::new(
            u32::try_from(unix_ns / 1_000_000_000).unwrap_or(u32::MAX),
            (unix_ns % 1_000_000_000) as u32,
        )),
        frame_id: format!("cam/{serial}"),
        width,
        height,
        encoding: "16UC1".into(),
        step: width * 2,
        data: data.into(),
    }
}

/// Checks a decoded image: its encoding, its layout, and its size when `expect` gives one.
///
/// # Errors
/// See [`DepthError`].
pub fn check(img: &RawImage, expect: Option<(u32, u32)>) -> Result<(), DepthError> {
    if img.encoding != "16UC1" {
        return Err(DepthError::Encoding(img.encoding.clone()));
    }
    if let Some((w, h)) = expect {
        if (img.width, img.height) != (w, h) {
            return Err(DepthError::Size {
                got_w: img.width,
                got_h: img.height,
                want_w: w,
                want_h: h,
            });
        }
    }
    let want = u64::from(img.step) * u64::from(img.height);
    if u64::from(img.step) != u64::from(img.width) * 2 || img.data.len() as u64 != want {
        return Err(DepthError::Layout {
            width: img.width,
            height: img.height,
            step: img.step,
            bytes: img.data.len(),
        });
    }
    Ok(())
}

/// The image of a message ([`check`]ed), its pixels not yet converted.
///
/// # Errors
/// See [`DepthError`].
pub fn decode_image(data: &[u8], expect: Option<(u32, u32)>) -> Result<RawImage, DepthError> {
    let img = decode_header(data)?;
    check(&img, expect)?;
    Ok(img)
}

/// The image of a message, unchecked (for an index that reports a bad frame later).
///
/// # Errors
/// [`DepthError::Decode`].
pub fn decode_header(data: &[u8]) -> Result<RawImage, DepthError> {
    RawImage::decode(data).map_err(|e| DepthError::Decode(e.to_string()))
}

/// The counts of a checked image ([`decode_image`]) into `out` (as many as both hold).
pub fn pixels_into(img: &RawImage, out: &mut [u16]) {
    for (d, s) in out.iter_mut().zip(img.data.chunks_exact(2)) {
        *d = u16::from_le_bytes([s[0], s[1]]);
    }
}

/// A depth message decoded whole.
///
/// # Errors
/// See [`DepthError`].
pub fn decode(data: &[u8]) -> Result<Depth, DepthError> {
    let img = decode_image(data, None)?;
    let mut depth = vec![0u16; img.data.len() / 2];
    pixels_into(&img, &mut depth);
    Ok(Depth {
        width: img.width,
        height: img.height,
        timestamp_ns: img.timestamp.map(|t| t.total_nanos()),
        depth,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Encode;

    fn bytes(img: &RawImage) -> Vec<u8> {
        let mut b = Vec::new();
        img.encode(&mut b).unwrap_or_default();
        b
    }

    #[test]
    fn a_frame_round_trips_and_bad_ones_say_why() {
        let d = [0u16, 1, 700, u16::MAX, 5, 6];
        let img = encode("A1", 3, 2, &d, 1_700_000_000_123_456_789);
        let back = decode(&bytes(&img)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.depth, d);
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.timestamp_ns, Some(1_700_000_000_123_456_789));
        assert_eq!(
            decode_image(&bytes(&img), Some((4, 2))).unwrap_err(),
            DepthError::Size {
                got_w: 3,
                got_h: 2,
                want_w: 4,
                want_h: 2
            }
        );
        let mut e = img.clone();
        e.encoding = "mono16".into();
        assert!(matches!(decode(&bytes(&e)), Err(DepthError::Encoding(_))));
        let mut s = img.clone();
        s.step = 8;
        let e = decode(&bytes(&s)).unwrap_err().to_string();
        assert!(
            e.contains("step 8") && e.contains("width×2 = 6") && e.contains("= 12 bytes"),
            "{e}"
        );
        assert!(matches!(
            decode(b"\xff\xff\xff"),
            Err(DepthError::Decode(_))
        ));
    }
}
