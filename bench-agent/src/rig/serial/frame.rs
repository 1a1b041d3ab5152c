//! Byte framing of the rig-controller link: COBS (Cheshire & Baker 1999) around a payload
//! plus its CRC-16/CCITT-FALSE, each frame ended by one `0x00` byte.
//!
//! On the wire a frame is `COBS(payload ‖ crc16_le(payload)) ‖ 0x00`. COBS removes every
//! zero byte from the frame body, so `0x00` only ever ends a frame and a receiver that
//! joins mid-stream (or loses bytes) resynchronises at the next zero. The byte-by-byte
//! specification for firmware is `docs/rig-protocol.md`.
//!
//! [`Decoder`] turns a byte stream into payloads, rejecting and classifying every
//! malformed frame ([`FrameError`]) instead of failing: the link survives line noise.

/// Largest payload (message type, sequence and body), bytes.
pub const MAX_PAYLOAD: usize = 250;
/// Largest encoded frame without its `0x00` delimiter: COBS adds at most one byte per 254
/// plus one, and the CRC adds two.
pub const MAX_ENCODED: usize = MAX_PAYLOAD + 2 + 2;

/// Why a received frame was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameError {
    /// The COBS code bytes do not describe the frame (a code points past its end, or a
    /// zero inside the body).
    BadCobs,
    /// The decoded frame is shorter than a type, a sequence and a CRC (4 bytes).
    TooShort,
    /// The CRC over the payload does not match the frame's last two bytes.
    BadCrc,
    /// More than [`MAX_ENCODED`] bytes arrived without a delimiter.
    Oversize,
    /// A well-framed payload whose message type is not in the protocol.
    UnknownType,
    /// A known message type whose body has the wrong length or an invalid field.
    BadBody,
}

impl FrameError {
    /// Every kind, in the order of [`FrameCounts`]' fields.
    pub const ALL: [FrameError; 6] = [
        FrameError::BadCobs,
        FrameError::TooShort,
        FrameError::BadCrc,
        FrameError::Oversize,
        FrameError::UnknownType,
        FrameError::BadBody,
    ];

    /// A short name for logs and errors.
    pub fn name(self) -> &'static str {
        match self {
            FrameError::BadCobs => "bad COBS",
            FrameError::TooShort => "too short",
            FrameError::BadCrc => "bad CRC",
            FrameError::Oversize => "oversize",
            FrameError::UnknownType => "unknown type",
            FrameError::BadBody => "bad body",
        }
    }
}

/// Malformed frames counted by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// [`FrameError::BadCobs`].
    pub bad_cobs: u64,
    /// [`FrameError::TooShort`].
    pub too_short: u64,
    /// [`FrameError::BadCrc`].
    pub bad_crc: u64,
    /// [`FrameError::Oversize`].
    pub oversize: u64,
    /// [`FrameError::UnknownType`].
    pub unknown_type: u64,
    /// [`FrameError::BadBody`].
    pub bad_body: u64,
}

impl FrameCounts {
    /// Count one `e`.
    pub fn add(&mut self, e: FrameError) {
        let c = match e {
            FrameError::BadCobs => &mut self.bad_cobs,
            FrameError::TooShort => &mut self.too_short,
            FrameError::BadCrc => &mut self.bad_crc,
            FrameError::Oversize => &mut self.oversize,
            FrameError::UnknownType => &mut self.unknown_type,
            FrameError::BadBody => &mut self.bad_body,
        };
        *c += 1;
    }

    /// All malformed frames.
    pub fn total(&self) -> u64 {
        self.bad_cobs
            + self.too_short
            + self.bad_crc
            + self.oversize
            + self.unknown_type
            + self.bad_body
    }
}

/// CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final
/// XOR. Check value: `crc16(b"123456789") == 0x29B1`.
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// COBS-encode `data` (no delimiter appended).
pub fn cobs_encode(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.len() + data.len() / 254 + 2);
    let mut code_at = 0;
    out.push(0);
    let mut code: u8 = 1;
    for &b in data {
        if b == 0 {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
        } else {
            out.push(b);
            code += 1;
            if code == 0xFF {
                out[code_at] = code;
                code_at = out.len();
                out.push(0);
                code = 1;
            }
        }
    }
    out[code_at] = code;
    out
}

/// Decode one COBS block (the bytes between two delimiters, none of them zero).
pub fn cobs_decode(enc: &[u8]) -> Result<Vec<u8>, FrameError> {
    let mut out = Vec::with_capacity(enc.len());
    let mut i = 0;
    while i < enc.len() {
        let code = enc[i] as usize;
        let end = i + code; // index of the next code byte
        if code == 0 || end > enc.len() {
            // A zero code, or a block running past the end.
            return Err(FrameError::BadCobs);
        }
        let block = &enc[i + 1..end];
        if block.contains(&0) {
            return Err(FrameError::BadCobs);
        }
        out.extend_from_slice(block);
        i = end;
        if code < 0xFF && i < enc.len() {
            out.push(0);
        }
    }
    Ok(out)
}

/// The bytes to write for `payload`: COBS of payload + CRC, then the `0x00` delimiter.
/// Panics in debug builds if the payload exceeds [`MAX_PAYLOAD`] (messages never do).
pub fn encode_frame(payload: &[u8]) -> Vec<u8> {
    debug_assert!(payload.len() <= MAX_PAYLOAD);
    let mut raw = Vec::with_capacity(payload.len() + 2);
    raw.extend_from_slice(payload);
    raw.extend_from_slice(&crc16(payload).to_le_bytes());
    let mut out = cobs_encode(&raw);
    out.push(0);
    out
}

/// Check and strip the CRC of one decoded COBS block.
pub fn check_crc(decoded: &[u8]) -> Result<&[u8], FrameError> {
    if decoded.len() < 4 {
        return Err(FrameError::TooShort);
    }
    let (payload, crc) = decoded.split_at(decoded.len() - 2);
    if crc16(payload).to_le_bytes() != [crc[0], crc[1]] {
        return Err(FrameError::BadCrc);
    }
    Ok(payload)
}

/// One decoded frame: its CRC-checked payload, or why it was dropped.
pub type FrameResult<'a> = Result<&'a [u8], FrameError>;

/// Streaming frame decoder: feed it bytes as they arrive, get payloads or errors.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    overflow: bool,
}

impl Decoder {
    /// A decoder waiting for its first delimiter-ended frame.
    pub fn new() -> Self {
        Decoder::default()
    }

    /// Feed `bytes`; `out` is called once per completed frame with its CRC-checked
    /// payload or the reason it was dropped. Empty frames (two delimiters in a row, used
    /// to resynchronise) are ignored silently.
    pub fn feed(&mut self, bytes: &[u8], out: &mut dyn FnMut(FrameResult<'_>)) {
        for &b in bytes {
            if b != 0 {
                if self.buf.len() >= MAX_ENCODED {
                    self.overflow = true;
                } else {
                    self.buf.push(b);
                }
                continue;
            }
            if self.overflow {
                out(Err(FrameError::Oversize));
            } else if !self.buf.is_empty() {
                match cobs_decode(&self.buf) {
                    Ok(dec) => out(check_crc(&dec)),
                    Err(e) => out(Err(e)),
                }
            }
            self.buf.clear();
            self.overflow = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn cobs_known_vectors_and_round_trip() {
        // Vectors from the COBS paper / Wikipedia's table.
        assert_eq!(cobs_encode(&[0x00]), vec![0x01, 0x01]);
        assert_eq!(cobs_encode(&[0x00, 0x00]), vec![0x01, 0x01, 0x01]);
        assert_eq!(
            cobs_encode(&[0x11, 0x22, 0x00, 0x33]),
            vec![0x03, 0x11, 0x22, 0x02, 0x33]
        );
        assert_eq!(
            cobs_encode(&[0x11, 0x00, 0x00, 0x00]),
            vec![0x02, 0x11, 0x01, 0x01, 0x01]
        );
        let long: Vec<u8> = (1..=254).collect();
        let enc = cobs_encode(&long);
        assert_eq!(enc[0], 0xFF);
        assert_eq!(enc.len(), 256);
        for data in [
            vec![],
            vec![0u8],
            vec![1, 2, 0, 3, 0, 0, 4],
            long.clone(),
            (0..=255u8).cycle().take(250).collect(),
        ] {
            let enc = cobs_encode(&data);
            assert!(!enc.contains(&0));
            assert_eq!(cobs_decode(&enc).unwrap(), data, "{data:?}");
        }
        assert_eq!(cobs_decode(&[0x05, 0x11]), Err(FrameError::BadCobs));
    }

    #[test]
    fn decoder_resyncs_and_classifies() {
        let mut got = Vec::new();
        let mut d = Decoder::new();
        let good = encode_frame(&[0x05, 7, 1, 2, 3, 4]);
        let mut bad_crc = good.clone();
        bad_crc[2] ^= 0x40;
        let mut stream = vec![0x42, 0x43]; // noise before the first delimiter
        stream.push(0);
        stream.extend_from_slice(&good);
        stream.extend_from_slice(&bad_crc);
        stream.extend_from_slice(&[0x09, 0x01, 0x00]); // COBS code past the end
        stream.extend(std::iter::repeat_n(0x11, MAX_ENCODED + 10));
        stream.push(0);
        stream.extend_from_slice(&good);
        d.feed(&stream, &mut |r| got.push(r.map(<[u8]>::to_vec)));
        assert_eq!(
            got,
            vec![
                Err(FrameError::BadCobs),
                Ok(vec![0x05, 7, 1, 2, 3, 4]),
                Err(FrameError::BadCrc),
                Err(FrameError::BadCobs),
                Err(FrameError::Oversize),
                Ok(vec![0x05, 7, 1, 2, 3, 4]),
            ]
        );
    }
}
