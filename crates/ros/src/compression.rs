//! Compressed chunks of recordings: zstd and LZ4 (MCAP), bzip2 and LZ4 (ROS 1 bags), each
//! decoded by a pure-Rust crate (`ruzstd`, `lz4_flex`'s frame format, `bzip2` on
//! `libbz2-rs-sys`), so reading a compressed recording adds no C build. A chunk states its
//! uncompressed size; a decoder that gives more or less is an error, and no chunk may claim
//! more than [`MAX_CHUNK_BYTES`] (a bomb is refused before it is inflated).

use std::io::{Read, Write};

/// The largest uncompressed chunk read (bytes).
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// A chunk compression.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Codec {
    /// Zstandard frames (MCAP's `zstd`).
    Zstd,
    /// LZ4 frames (MCAP's `lz4`, a bag's `lz4`).
    Lz4,
    /// bzip2 (a bag's `bz2`).
    Bz2,
}

impl Codec {
    /// The codec an MCAP chunk names (`""`: uncompressed, `None` inside `Ok`).
    pub fn of_mcap(name: &str) -> Result<Option<Codec>, String> {
        match name {
            "" => Ok(None),
            "zstd" => Ok(Some(Codec::Zstd)),
            "lz4" => Ok(Some(Codec::Lz4)),
            other => Err(format!(
                "a chunk compressed with {other:?} (MCAP chunks are read uncompressed, zstd or lz4)"
            )),
        }
    }

    /// The codec a bag chunk names (`none`: uncompressed).
    pub fn of_bag(name: &str) -> Result<Option<Codec>, String> {
        match name {
            "none" => Ok(None),
            "bz2" => Ok(Some(Codec::Bz2)),
            "lz4" => Ok(Some(Codec::Lz4)),
            other => Err(format!(
                "a chunk compressed with {other:?} (bag chunks are read uncompressed, bz2 or lz4)"
            )),
        }
    }

    /// Its name in a bag's chunk header.
    pub fn bag_name(self) -> &'static str {
        match self {
            Codec::Zstd => "zstd",
            Codec::Lz4 => "lz4",
            Codec::Bz2 => "bz2",
        }
    }
}

/// `data` decompressed by `codec` into exactly `size` bytes.
pub fn decompress(codec: Codec, data: &[u8], size: u64) -> Result<Vec<u8>, String> {
    if size > MAX_CHUNK_BYTES {
        return Err(format!(
            "a chunk that claims {size} bytes uncompressed (more than the {MAX_CHUNK_BYTES} read)"
        ));
    }
    let mut out = Vec::with_capacity(size as usize);
    let read = |r: &mut dyn Read, out: &mut Vec<u8>| r.take(size + 1).read_to_end(out);
    let result = match codec {
        Codec::Zstd => ruzstd::decoding::StreamingDecoder::new(data)
            .map_err(|e| std::io::Error::other(e.to_string()))
            .and_then(|mut d| read(&mut d, &mut out)),
        Codec::Lz4 => read(&mut lz4_flex::frame::FrameDecoder::new(data), &mut out),
        Codec::Bz2 => read(&mut bzip2::read::BzDecoder::new(data), &mut out),
    };
    result.map_err(|e| format!("a {} chunk that does not decode: {e}", codec.bag_name()))?;
    if out.len() as u64 != size {
        return Err(format!(
            "a {} chunk that decodes to {} bytes, not the {size} it states",
            codec.bag_name(),
            out.len()
        ));
    }
    Ok(out)
}

/// `data` compressed by `codec` (the writers' and the tests').
pub fn compress(codec: Codec, data: &[u8]) -> std::io::Result<Vec<u8>> {
    match codec {
        Codec::Zstd => Ok(ruzstd::encoding::compress_to_vec(
            data,
            ruzstd::encoding::CompressionLevel::Fastest,
        )),
        Codec::Lz4 => {
            let mut e = lz4_flex::frame::FrameEncoder::new(Vec::new());
            e.write_all(data)?;
            e.finish().map_err(std::io::Error::other)
        }
        Codec::Bz2 => {
            let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::default());
            e.write_all(data)?;
            e.finish()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_codec_round_trips_and_a_wrong_size_or_corruption_is_an_error() {
        let data: Vec<u8> = (0..100_000u32)
            .flat_map(|k| (k % 251).to_le_bytes())
            .collect();
        for codec in [Codec::Zstd, Codec::Lz4, Codec::Bz2] {
            let packed = compress(codec, &data).unwrap();
            assert!(packed.len() < data.len() / 2, "{codec:?}");
            assert_eq!(decompress(codec, &packed, data.len() as u64).unwrap(), data);
            let short = decompress(codec, &packed, data.len() as u64 - 1).unwrap_err();
            assert!(short.contains("not the"), "{codec:?}: {short}");
            let long = decompress(codec, &packed, data.len() as u64 + 1).unwrap_err();
            assert!(long.contains("not the"), "{codec:?}: {long}");
            let mut bad = packed.clone();
            let mid = bad.len() / 2;
            bad.truncate(mid);
            assert!(
                decompress(codec, &bad, data.len() as u64).is_err(),
                "{codec:?}"
            );
        }
        assert!(decompress(Codec::Zstd, &[], MAX_CHUNK_BYTES + 1)
            .unwrap_err()
            .contains("claims"));
        assert_eq!(Codec::of_mcap("zstd"), Ok(Some(Codec::Zstd)));
        assert_eq!(Codec::of_bag("none"), Ok(None));
        assert!(Codec::of_mcap("brotli").unwrap_err().contains("brotli"));
    }
}
