//! `.npy` (format 1.0) encoding of depth images, to bytes: what an [`crate::EvalInput`]'s
//! `depth.images[].path` files hold. No IO here; the caller writes the bytes.

/// A `(height, width)` C-order `<u2` array (depth in mm).
pub fn encode_u16(width: u32, height: u32, data: &[u16]) -> Vec<u8> {
    let mut out = header("<u2", width, height);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// A `(height, width)` C-order `<f4` array (depth in m).
pub fn encode_f32(width: u32, height: u32, data: &[f32]) -> Vec<u8> {
    let mut out = header("<f4", width, height);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn header(descr: &str, width: u32, height: u32) -> Vec<u8> {
    let mut dict =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({height}, {width}), }}");
    // Magic (6) + version (2) + length (2) + dict + '\n', padded to a multiple of 64.
    let unpadded = 10 + dict.len() + 1;
    dict.extend(std::iter::repeat_n(
        ' ',
        unpadded.next_multiple_of(64) - unpadded,
    ));
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_data_follows() {
        let b = encode_u16(3, 2, &[1, 2, 3, 4, 5, 6]);
        assert_eq!(&b[..6], b"\x93NUMPY");
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let h = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
        assert!(h.contains("'shape': (2, 3)") && h.ends_with('\n'));
        assert_eq!(b.len(), 10 + hlen + 12);
        assert_eq!(&b[10 + hlen..10 + hlen + 2], &[1, 0]);
        let f = encode_f32(1, 1, &[1.5]);
        assert_eq!(&f[f.len() - 4..], &1.5f32.to_le_bytes());
    }
}
