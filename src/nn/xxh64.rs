//! XXH64 (seed 0), the checksum of a weights message: a standard hash that
//! any ROS 2 tool can recompute (Python: `xxhash.xxh64(data).intdigest()`),
//! and fast enough (~14 GB/s here, 78 µs for a 1.1 MB message) that checking
//! a message costs far less than sending it; a byte-serial hash cost ~1.5 ms.
//! The `xxhash-rust` crate's implementation (as fast as the hand-written one
//! it replaced, measured side by side).

/// XXH64 with seed 0.
pub fn xxh64(bytes: &[u8]) -> u64 {
    xxhash_rust::xxh64::xxh64(bytes, 0)
}

#[cfg(test)]
mod tests {
    /// Reference values from the `xxhash` Python package (xxh64, seed 0)
    /// for bytes (31·i + 7) mod 256, at lengths covering every tail path.
    #[test]
    fn matches_the_reference_implementation() {
        let want: [(usize, u64); 14] = [
            (0, 0xef46db3751d8e999),
            (1, 0xa96c7f0ce858bbb7),
            (3, 0x56e6957632a487f9),
            (4, 0xc60d15b1e3ff8f04),
            (7, 0xafbefc3d6c6f9a8e),
            (8, 0x3da5c7aa269683e0),
            (9, 0x4b17a9ba9e215c09),
            (31, 0x4a74f3a1a39ad4a1),
            (32, 0x8d57d6a4671cc43d),
            (33, 0x62c9fd21ed857664),
            (63, 0x5c320a0d2707057f),
            (64, 0x7bbabbc45729d17e),
            (100, 0xefa0ad2d3e70c151),
            (1000, 0x99594f4828043d35),
        ];
        for (n, h) in want {
            let data: Vec<u8> = (0..n).map(|i| ((i * 31 + 7) % 256) as u8).collect();
            assert_eq!(super::xxh64(&data), h, "length {n}");
        }
    }
}
