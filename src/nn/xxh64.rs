//! XXH64 (seed 0), the checksum of a weights message: a standard hash that
//! any ROS 2 tool can recompute (Python: `xxhash.xxh64(data).intdigest()`),
//! and fast enough (~8 bytes a cycle) that checking a 1 MB message costs
//! far less than sending it; a byte-serial hash cost ~1.5 ms here.

const P1: u64 = 0x9E37_79B1_85EB_CA87;
const P2: u64 = 0xC2B2_AE3D_27D4_EB4F;
const P3: u64 = 0x1656_67B1_9E37_79F9;
const P4: u64 = 0x85EB_CA77_C2B2_AE63;
const P5: u64 = 0x27D4_EB2F_1656_67C5;

fn round(acc: u64, lane: u64) -> u64 {
    acc.wrapping_add(lane.wrapping_mul(P2))
        .rotate_left(31)
        .wrapping_mul(P1)
}

fn merge(h: u64, v: u64) -> u64 {
    (h ^ round(0, v)).wrapping_mul(P1).wrapping_add(P4)
}

fn u64_at(b: &[u8]) -> u64 {
    u64::from_le_bytes(b[..8].try_into().expect("8 bytes"))
}

/// XXH64 with seed 0.
pub fn xxh64(bytes: &[u8]) -> u64 {
    let len = bytes.len();
    let mut rest = bytes;
    let mut h = if len >= 32 {
        let mut v = [P1.wrapping_add(P2), P2, 0, 0u64.wrapping_sub(P1)];
        let mut stripes = rest.chunks_exact(32);
        for s in &mut stripes {
            for (i, v) in v.iter_mut().enumerate() {
                *v = round(*v, u64_at(&s[8 * i..]));
            }
        }
        rest = stripes.remainder();
        let mut h = v[0]
            .rotate_left(1)
            .wrapping_add(v[1].rotate_left(7))
            .wrapping_add(v[2].rotate_left(12))
            .wrapping_add(v[3].rotate_left(18));
        for v in v {
            h = merge(h, v);
        }
        h
    } else {
        P5
    };
    h = h.wrapping_add(len as u64);
    let mut words = rest.chunks_exact(8);
    for w in &mut words {
        h ^= round(0, u64_at(w));
        h = h.rotate_left(27).wrapping_mul(P1).wrapping_add(P4);
    }
    rest = words.remainder();
    if rest.len() >= 4 {
        let k = u32::from_le_bytes(rest[..4].try_into().expect("4 bytes")) as u64;
        h ^= k.wrapping_mul(P1);
        h = h.rotate_left(23).wrapping_mul(P2).wrapping_add(P3);
        rest = &rest[4..];
    }
    for &b in rest {
        h ^= (b as u64).wrapping_mul(P5);
        h = h.rotate_left(11).wrapping_mul(P1);
    }
    h ^= h >> 33;
    h = h.wrapping_mul(P2);
    h ^= h >> 29;
    h = h.wrapping_mul(P3);
    h ^ (h >> 32)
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
