//! The codec chain of every array of a store, stated once: `bytes` (little endian) -> `zstd`
//! (level 3) -> `crc32c`, and the content hash that ties a decoded chunk to its place.
//!
//! Chunks are written through zarrs with these codecs (`codecs`) and read back here
//! (`decode`), with bounds that zarrs does not keep: the encoded chunk may be at most what the
//! encoder can make of its decoded size (`max_encoded_len`), and it is decompressed into a
//! buffer of exactly the decoded size, so no chunk, however made, sizes an allocation (a zstd
//! frame that claims or yields more is refused, not followed). `open` refuses an array whose
//! metadata names any other chain, so this is the decoder of every chunk a store holds.

use std::cell::RefCell;
use std::sync::Arc;

use zarrs::array::codec::api::BytesToBytesCodecTraits;

/// The zstd level of every chunk.
const ZSTD_LEVEL: i32 = 3;
/// Bytes of the crc32c checksum after the compressed data (little endian).
const CRC_LEN: usize = 4;
/// Name of the content hash, as the store's metadata records it.
pub(super) const HASH_NAME: &str = "xxh3_64";

/// The bytes-to-bytes codecs after `bytes` (little endian), in order.
pub(super) fn codecs() -> Vec<Arc<dyn BytesToBytesCodecTraits>> {
    vec![
        Arc::new(zarrs::array::codec::ZstdCodec::new(ZSTD_LEVEL, false)),
        Arc::new(zarrs::array::codec::Crc32cCodec::new()),
    ]
}

/// The largest encoded chunk of `decoded` bytes: zstd's bound for one-shot compression (what
/// the writer uses) and the checksum.
pub(super) fn max_encoded_len(decoded: usize) -> usize {
    zstd::zstd_safe::compress_bound(decoded).saturating_add(CRC_LEN)
}

thread_local! {
    /// One decompression context per thread: making one allocates, decoding with it does not.
    static DECOMPRESSOR: RefCell<Option<zstd::bulk::Decompressor<'static>>> = const { RefCell::new(None) };
}

/// Decodes an encoded chunk into `out`, which must be exactly its decoded size: checks the
/// crc32c, then decompresses, refusing a frame that yields more or fewer bytes. The error
/// says what is wrong, for a message that names the chunk.
pub(super) fn decode_into(encoded: &[u8], out: &mut [u8]) -> Result<(), String> {
    if encoded.len() < CRC_LEN {
        return Err(format!("it is {} bytes long, too short for a chunk", encoded.len()));
    }
    let (body, crc) = encoded.split_at(encoded.len() - CRC_LEN);
    let stored = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let computed = crc32c::crc32c(body);
    if stored != computed {
        return Err(format!("its crc32c checksum is {computed:08x}, the chunk records {stored:08x}"));
    }
    let n = DECOMPRESSOR.with(|cell| {
        let mut cell = cell.borrow_mut();
        if cell.is_none() {
            *cell = Some(zstd::bulk::Decompressor::new().map_err(|e| format!("cannot start zstd: {e}"))?);
        }
        let decompressor = cell.as_mut().ok_or("no zstd decompressor")?;
        decompressor
            .decompress_to_buffer(body, out)
            .map_err(|e| format!("its zstd data does not decompress to {} bytes: {e}", out.len()))
    })?;
    if n != out.len() {
        return Err(format!("its zstd data decompresses to {n} bytes, not {}", out.len()));
    }
    Ok(())
}

/// Decodes an encoded chunk of `decoded_len` bytes (see `decode_into`).
pub(super) fn decode(encoded: &[u8], decoded_len: usize) -> Result<Vec<u8>, String> {
    let mut out = vec![0u8; decoded_len];
    decode_into(encoded, &mut out)?;
    Ok(out)
}

/// The content hash of a decoded chunk (its little-endian bytes): xxh3, 64 bits, seeded with
/// the chunk's place (`leaf * T + t` for a brick, 0 for a table), so that a chunk equal to
/// another one's bytes still fails in the other's place unless the two hold the same values.
pub(super) fn content_hash(bytes: &[u8], seed: u64) -> u64 {
    xxhash_rust::xxh3::xxh3_64_with_seed(bytes, seed)
}

/// The content hash as the metadata writes it: 16 hexadecimal digits.
pub(super) fn hash_text(hash: u64) -> String {
    format!("{hash:016x}")
}

/// Values stored little endian: the element types of a store's arrays.
pub(super) trait LittleEndian: Copy + Default {
    const SIZE: usize;
    fn from_le(bytes: &[u8]) -> Self;
    fn put_le(self, out: &mut Vec<u8>);
}

macro_rules! little_endian {
    ($($t:ty),*) => {$(
        impl LittleEndian for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn from_le(bytes: &[u8]) -> Self {
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(&bytes[..Self::SIZE]);
                <$t>::from_le_bytes(a)
            }
            fn put_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
little_endian!(f32, f64, i64, u64, u16, u32, u8);

/// The little-endian bytes of `values`.
pub(super) fn to_le_bytes<T: LittleEndian>(values: &[T]) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.len() * T::SIZE);
    for &v in values {
        v.put_le(&mut out);
    }
    out
}

/// Values from little-endian bytes (a whole number of them).
pub(super) fn from_le_bytes<T: LittleEndian>(bytes: &[u8]) -> Vec<T> {
    bytes.chunks_exact(T::SIZE).map(T::from_le).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chunk as zarrs writes it (zstd, then the crc32c of the compressed bytes).
    fn encode(bytes: &[u8]) -> Vec<u8> {
        let mut out = zstd::bulk::compress(bytes, ZSTD_LEVEL).unwrap();
        let crc = crc32c::crc32c(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    #[test]
    fn a_chunk_decodes_to_exactly_its_size_or_not_at_all() {
        let values: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.37).sin()).collect();
        let bytes = to_le_bytes(&values);
        let encoded = encode(&bytes);
        assert!(encoded.len() <= max_encoded_len(bytes.len()));
        assert_eq!(decode(&encoded, bytes.len()).unwrap(), bytes);
        assert_eq!(from_le_bytes::<f32>(&bytes), values);
        // Too small a buffer, too large a one, a flipped byte, a short file.
        assert!(decode(&encoded, bytes.len() - 4).unwrap_err().contains("does not decompress"));
        assert!(decode(&encoded, bytes.len() + 4).unwrap_err().contains("decompresses to 4000 bytes"));
        let mut flipped = encoded.clone();
        flipped[3] ^= 1;
        assert!(decode(&flipped, bytes.len()).unwrap_err().contains("checksum"));
        assert!(decode(&encoded[..3], bytes.len()).unwrap_err().contains("too short"));
    }

    #[test]
    fn a_zstd_bomb_is_refused_without_allocating_its_size() {
        // 1 GB of zeros compresses to a few tens of kB; decoding it into a brick-sized buffer
        // stops at the buffer's end.
        let mut c = zstd::bulk::Compressor::new(19).unwrap();
        let zeros = vec![0u8; 64 << 20];
        let mut frame = c.compress(&zeros).unwrap();
        let crc = crc32c::crc32c(&frame);
        frame.extend_from_slice(&crc.to_le_bytes());
        assert!(frame.len() < max_encoded_len(4096));
        assert!(decode(&frame, 4096).is_err());
    }

    proptest::proptest! {
        /// Arbitrary bytes, with or without a valid checksum, never panic the decoder, and
        /// what decodes has exactly the asked size.
        #[test]
        fn arbitrary_chunks_decode_exactly_or_fail(mut bytes in proptest::collection::vec(proptest::arbitrary::any::<u8>(), 0..4096),
                                                   len in 0usize..70_000, crc in proptest::arbitrary::any::<bool>(),
                                                   frame in proptest::arbitrary::any::<bool>()) {
            if frame {
                bytes = zstd::bulk::compress(&bytes, 1).unwrap();
            }
            if crc {
                let c = crc32c::crc32c(&bytes);
                bytes.extend_from_slice(&c.to_le_bytes());
            }
            if let Ok(out) = decode(&bytes, len) {
                proptest::prop_assert_eq!(out.len(), len);
            }
        }
    }

    #[test]
    fn the_content_hash_depends_on_the_place() {
        let bytes = to_le_bytes(&[1.0f32, 2.0, 3.0]);
        assert_ne!(content_hash(&bytes, 0), content_hash(&bytes, 1));
        assert_eq!(content_hash(&bytes, 7), content_hash(&bytes.clone(), 7));
        assert_eq!(hash_text(0xab), "00000000000000ab");
    }
}
