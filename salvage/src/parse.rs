//! Bounds-checked parsers for MCAP record bodies (<https://mcap.dev/spec>).
//!
//! Every parser works on a *prefix* of a body whose declared length is known: a field that
//! would run past the declared length is malformed ([`PErr::Bad`]); one that lies inside the
//! declared length but past the prefix asks for the whole body ([`PErr::Short`]). So the
//! header fields of a candidate record are checked from a few KiB before anything large is
//! read or allocated, and nothing is ever allocated from a length field that was not first
//! checked against the bytes really there.

use std::collections::BTreeMap;

use mcap::records::{Channel, MessageHeader, Metadata};

/// Why a body did not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PErr {
    /// The parse needs bytes past the prefix it was given (but inside the declared body).
    Short,
    /// The body is malformed.
    Bad(&'static str),
}

pub(crate) type PResult<T> = Result<T, PErr>;

/// A reading position in a body prefix.
pub(crate) struct Cur<'a> {
    buf: &'a [u8],
    pos: usize,
    end: usize,
}

impl<'a> Cur<'a> {
    /// `buf` is a prefix of a body declared to be `declared` bytes long.
    pub(crate) fn new(buf: &'a [u8], declared: usize) -> Self {
        Cur {
            buf,
            pos: 0,
            end: declared.max(buf.len()),
        }
    }

    /// The next `n` bytes.
    pub(crate) fn take(&mut self, n: usize) -> PResult<&'a [u8]> {
        let end = self
            .pos
            .checked_add(n)
            .ok_or(PErr::Bad("field length overflows"))?;
        if end > self.end {
            return Err(PErr::Bad("field runs past the end of its record"));
        }
        let s = self.buf.get(self.pos..end).ok_or(PErr::Short)?;
        self.pos = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> PResult<[u8; N]> {
        let s = self.take(N)?;
        s.try_into()
            .map_err(|_| PErr::Bad("internal: bad slice length"))
    }

    pub(crate) fn u8(&mut self) -> PResult<u8> {
        Ok(self.array::<1>()?[0])
    }

    pub(crate) fn u16(&mut self) -> PResult<u16> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    pub(crate) fn u32(&mut self) -> PResult<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    pub(crate) fn u64(&mut self) -> PResult<u64> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    /// Bytes left before the declared end.
    pub(crate) fn left(&self) -> usize {
        self.end.saturating_sub(self.pos)
    }

    /// Bytes read so far.
    pub(crate) fn pos(&self) -> usize {
        self.pos
    }

    /// A `uint32` length-prefixed UTF-8 string.
    pub(crate) fn string(&mut self) -> PResult<String> {
        let n = self.u32()? as usize;
        let s = self.take(n)?;
        String::from_utf8(s.to_vec()).map_err(|_| PErr::Bad("string is not UTF-8"))
    }

    /// A `uint32` length-prefixed byte array.
    pub(crate) fn bytes_u32(&mut self) -> PResult<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    /// A `uint64` length-prefixed byte array.
    pub(crate) fn bytes_u64(&mut self) -> PResult<&'a [u8]> {
        let n = usize::try_from(self.u64()?).map_err(|_| PErr::Bad("length overflows"))?;
        self.take(n)
    }

    /// A `Map<string, string>` (uint32 byte length, then key/value pairs).
    pub(crate) fn string_map(&mut self) -> PResult<BTreeMap<String, String>> {
        let bytes = self.bytes_u32()?;
        let mut inner = Cur::new(bytes, bytes.len());
        let mut map = BTreeMap::new();
        while inner.left() > 0 {
            let k = inner.string().map_err(short_is_bad)?;
            let v = inner.string().map_err(short_is_bad)?;
            if map.insert(k, v).is_some() {
                return Err(PErr::Bad("duplicate key in a map"));
            }
        }
        Ok(map)
    }

    /// A map or array of fixed-size entries (uint32 byte length): the number of entries.
    pub(crate) fn fixed_entries(&mut self, entry: usize) -> PResult<u64> {
        let bytes = self.bytes_u32()?;
        if entry == 0 || bytes.len() % entry != 0 {
            return Err(PErr::Bad("array length is not a whole number of entries"));
        }
        Ok((bytes.len() / entry) as u64)
    }

    /// Checks the end: with `exact`, nothing may follow the known fields.
    pub(crate) fn finish(&self, exact: bool) -> PResult<()> {
        if exact && self.left() != 0 {
            return Err(PErr::Bad("unexpected bytes after the record's fields"));
        }
        Ok(())
    }
}

fn short_is_bad(e: PErr) -> PErr {
    match e {
        PErr::Short => PErr::Bad("map entry runs past the end of its map"),
        bad => bad,
    }
}

/// The fields of a Chunk record before its records.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChunkHead {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: String,
    pub records_len: u64,
}

/// Longest compression name a chunk candidate may have (the registered ones are short).
const MAX_COMPRESSION_NAME: usize = 64;

/// The fields of a Chunk record before its records; the cursor is left at the records.
pub(crate) fn chunk_head(c: &mut Cur<'_>) -> PResult<ChunkHead> {
    let _message_start_time = c.u64()?;
    let _message_end_time = c.u64()?;
    let uncompressed_size = c.u64()?;
    let uncompressed_crc = c.u32()?;
    let clen = c.u32()? as usize;
    if clen > MAX_COMPRESSION_NAME {
        return Err(PErr::Bad("chunk compression name is implausibly long"));
    }
    let compression = String::from_utf8(c.take(clen)?.to_vec())
        .map_err(|_| PErr::Bad("chunk compression name is not UTF-8"))?;
    let records_len = c.u64()?;
    Ok(ChunkHead {
        uncompressed_size,
        uncompressed_crc,
        compression,
        records_len,
    })
}

/// A parsed record body. Byte fields borrow from the body buffer.
#[derive(Debug)]
pub(crate) enum Body<'a> {
    Header {
        profile: String,
    },
    /// A Footer (its fields are read from the end of the file, not here).
    Footer,
    Schema {
        id: u16,
        name: String,
        encoding: String,
        data: &'a [u8],
    },
    Channel(Channel),
    Message {
        header: MessageHeader,
        data: &'a [u8],
    },
    Chunk {
        head: ChunkHead,
        records: &'a [u8],
    },
    MessageIndex {
        channel_id: u16,
        entries: u64,
    },
    Attachment {
        log_time: u64,
        create_time: u64,
        name: String,
        media_type: String,
        data: &'a [u8],
        crc: u32,
    },
    Statistics {
        message_count: u64,
        chunk_count: u32,
    },
    Metadata(Metadata),
    /// Chunk Index, Attachment Index, Metadata Index, Summary Offset, Data End: parsed and
    /// checked, but nothing in them is salvaged.
    Index,
}

/// Parses the body of a record with opcode `op` (0x01..=0x0F). `buf` is a prefix of the
/// body, which is `declared` bytes long. With `exact`, no bytes may follow the known fields
/// (extra trailing fields are allowed by the spec, so this is only for resync candidates).
pub(crate) fn parse_body(op: u8, buf: &[u8], declared: usize, exact: bool) -> PResult<Body<'_>> {
    use mcap::records::op;
    let mut c = Cur::new(buf, declared);
    let body = match op {
        op::HEADER => header_body(&mut c)?,
        op::FOOTER => footer_body(&mut c, declared)?,
        op::SCHEMA => schema_body(&mut c)?,
        op::CHANNEL => channel_body(&mut c)?,
        op::MESSAGE => message_body(&mut c)?,
        op::CHUNK => chunk_body(&mut c)?,
        op::MESSAGE_INDEX => message_index_body(&mut c)?,
        op::CHUNK_INDEX => chunk_index_body(&mut c)?,
        op::ATTACHMENT => attachment_body(&mut c, buf)?,
        op::ATTACHMENT_INDEX => attachment_index_body(&mut c)?,
        op::STATISTICS => statistics_body(&mut c)?,
        op::METADATA => metadata_body(&mut c)?,
        op::METADATA_INDEX => metadata_index_body(&mut c)?,
        op::SUMMARY_OFFSET => summary_offset_body(&mut c)?,
        op::DATA_END => data_end_body(&mut c, declared)?,
        _ => return Err(PErr::Bad("not a known opcode")),
    };
    c.finish(exact)?;
    Ok(body)
}

/// A Header body: profile and library strings (the library is not kept).
fn header_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let profile = c.string()?;
    let _library = c.string()?;
    Ok(Body::Header { profile })
}

/// A Footer body, which must be exactly 20 bytes (`declared`, the body's declared length):
/// summary start, summary offset start (file offsets) and summary CRC, read and dropped.
fn footer_body<'a>(c: &mut Cur<'a>, declared: usize) -> PResult<Body<'a>> {
    if declared != 20 {
        return Err(PErr::Bad("footer record is not 20 bytes"));
    }
    c.u64()?;
    c.u64()?;
    c.u32()?;
    Ok(Body::Footer)
}

/// A Schema body: id, name, encoding and `uint32` length-prefixed data (borrowed).
fn schema_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let id = c.u16()?;
    let name = c.string()?;
    let encoding = c.string()?;
    let data = c.bytes_u32()?;
    Ok(Body::Schema {
        id,
        name,
        encoding,
        data,
    })
}

/// A Channel body: id, schema id, topic, message encoding and metadata map.
fn channel_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let id = c.u16()?;
    let schema_id = c.u16()?;
    let topic = c.string()?;
    let message_encoding = c.string()?;
    let metadata = c.string_map()?;
    Ok(Body::Channel(Channel {
        id,
        schema_id,
        topic,
        message_encoding,
        metadata,
    }))
}

/// A Message body: its header (log and publish times in ns), then data filling the rest of
/// the declared body (borrowed).
fn message_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let header = MessageHeader {
        channel_id: c.u16()?,
        sequence: c.u32()?,
        log_time: c.u64()?,
        publish_time: c.u64()?,
    };
    let n = c.left();
    let data = c.take(n)?;
    Ok(Body::Message { header, data })
}

/// A Chunk body: its head ([`chunk_head`]), then records (borrowed) that must fill the rest
/// of the declared body exactly, and for an uncompressed chunk match its uncompressed size.
fn chunk_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let head = chunk_head(c)?;
    let (uncompressed_size, records_len) = (head.uncompressed_size, head.records_len);
    // The records must fill the rest of the body exactly (trailing fields would
    // come after them; no writer adds any, and a mismatch here is the strongest
    // sign of a corrupt or false chunk header).
    if records_len != c.left() as u64 {
        return Err(PErr::Bad(
            "chunk records length does not match the record length",
        ));
    }
    if head.compression.is_empty() && records_len != uncompressed_size {
        return Err(PErr::Bad(
            "uncompressed chunk's size does not match its records length",
        ));
    }
    let records = c.take(c.left())?;
    Ok(Body::Chunk { head, records })
}

/// A Message Index body: channel id and a map of 16-byte (log time, offset) entries,
/// counted.
fn message_index_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let channel_id = c.u16()?;
    let entries = c.fixed_entries(16)?;
    Ok(Body::MessageIndex {
        channel_id,
        entries,
    })
}

/// A Chunk Index body, checked field by field: message start/end times, chunk start
/// offset and length, the 10-byte message index offsets map, message index length,
/// compression, compressed and uncompressed sizes.
fn chunk_index_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    for _ in 0..4 {
        c.u64()?;
    }
    c.fixed_entries(10)?;
    c.u64()?;
    c.string()?;
    c.u64()?;
    c.u64()?;
    Ok(Body::Index)
}

/// An Attachment body: log and create times (ns), name, media type, `uint64`
/// length-prefixed data (borrowed) and CRC. A non-zero CRC is checked against the bytes of
/// `buf` (the body prefix the cursor reads) before it.
fn attachment_body<'a>(c: &mut Cur<'a>, buf: &[u8]) -> PResult<Body<'a>> {
    let log_time = c.u64()?;
    let create_time = c.u64()?;
    let name = c.string()?;
    let media_type = c.string()?;
    let data = c.bytes_u64()?;
    let crc_at = c.pos;
    let crc = c.u32()?;
    if crc != 0 {
        let covered = buf.get(..crc_at).ok_or(PErr::Short)?;
        if crc32fast::hash(covered) != crc {
            return Err(PErr::Bad("attachment crc mismatch"));
        }
    }
    Ok(Body::Attachment {
        log_time,
        create_time,
        name,
        media_type,
        data,
        crc,
    })
}

/// An Attachment Index body, checked field by field: offset, length, log and create times,
/// data size, name and media type.
fn attachment_index_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    for _ in 0..5 {
        c.u64()?;
    }
    c.string()?;
    c.string()?;
    Ok(Body::Index)
}

/// A Statistics body: the message and chunk counts are kept; the other counts, the
/// message start/end times and the 10-byte channel message counts map are checked.
fn statistics_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let message_count = c.u64()?;
    let _schema_count = c.u16()?;
    let _channel_count = c.u32()?;
    let _attachment_count = c.u32()?;
    let _metadata_count = c.u32()?;
    let chunk_count = c.u32()?;
    let _start = c.u64()?;
    let _end = c.u64()?;
    c.fixed_entries(10)?;
    Ok(Body::Statistics {
        message_count,
        chunk_count,
    })
}

/// A Metadata body: name and string map.
fn metadata_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    let name = c.string()?;
    let metadata = c.string_map()?;
    Ok(Body::Metadata(Metadata { name, metadata }))
}

/// A Metadata Index body, checked field by field: offset, length and name.
fn metadata_index_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    c.u64()?;
    c.u64()?;
    c.string()?;
    Ok(Body::Index)
}

/// A Summary Offset body: group opcode (a known one or a private one, 0x80 and up), then
/// group start and length.
fn summary_offset_body<'a>(c: &mut Cur<'a>) -> PResult<Body<'a>> {
    use mcap::records::op;
    let group = c.u8()?;
    if !(op::HEADER..=op::DATA_END).contains(&group) && group < 0x80 {
        return Err(PErr::Bad("summary offset names an invalid opcode"));
    }
    c.u64()?;
    c.u64()?;
    Ok(Body::Index)
}

/// A Data End body (`declared` bytes, at least 4): the data section CRC, checked for room.
fn data_end_body<'a>(c: &mut Cur<'a>, declared: usize) -> PResult<Body<'a>> {
    if declared < 4 {
        return Err(PErr::Bad("data end record is too short"));
    }
    c.u32()?;
    Ok(Body::Index)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn short_and_bad_are_told_apart() {
        // A schema whose data is declared as 100 bytes inside a 120-byte body: the prefix
        // holds only the header, so the parse asks for more.
        let mut body = vec![1, 0];
        body.extend(1u32.to_le_bytes());
        body.push(b'a');
        body.extend(0u32.to_le_bytes());
        body.extend(100u32.to_le_bytes());
        let declared = body.len() + 100;
        assert_eq!(
            parse_body(mcap::records::op::SCHEMA, &body, declared, true).unwrap_err(),
            PErr::Short
        );
        // Declared too short for the data: malformed.
        assert!(matches!(
            parse_body(mcap::records::op::SCHEMA, &body, body.len() + 10, true),
            Err(PErr::Bad(_))
        ));
    }

    #[test]
    fn huge_string_length_is_bad_not_an_allocation() {
        let mut body = vec![];
        body.extend(u32::MAX.to_le_bytes());
        assert!(matches!(
            parse_body(mcap::records::op::METADATA, &body, body.len(), false),
            Err(PErr::Bad(_))
        ));
    }
}
