//! Seed derivation: SplitMix64 (Steele, Lea & Flood 2014), the one mixer every kind draws its
//! per-item, per-run and per-restart seeds from. Nearby inputs give unrelated outputs, so seeds
//! may be built by adding or XOR-ing small numbers onto a master seed.

const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's output for the state `z` (the state advanced by the golden gamma, then
/// finalised).
pub fn splitmix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(GOLDEN);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of item `index` of a stream seeded `seed`: SplitMix64 at state `seed·γ + index`.
pub fn mix(seed: u64, index: u64) -> u64 {
    splitmix64(seed.wrapping_mul(GOLDEN).wrapping_add(index))
}

/// A seed that only the holder of `secret` can compute: SipHash-2-4 keyed by the secret, of
/// (`a`, `b`). Unlike [`mix`], whose SplitMix64 steps can all be undone, an output does not give
/// the key back, so seeds handed out to workers do not reveal it.
pub fn keyed(secret: u64, a: u64, b: u64) -> u64 {
    use std::hash::Hasher;
    let mut h = siphasher::sip::SipHasher24::new_with_keys(secret, !secret);
    h.write_u64(a);
    h.write_u64(b);
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference outputs of SplitMix64 seeded 1234567 (the first five values of the
    /// generator in Vigna's splitmix64.c), each the output for the state advanced k times.
    #[test]
    fn splitmix64_matches_the_reference_generator() {
        let expected = [
            6457827717110365317u64,
            3203168211198807973,
            9817491932198370423,
            4593380528125082431,
            16408922859458223821,
        ];
        for (k, want) in expected.iter().enumerate() {
            let state = 1234567u64.wrapping_add(GOLDEN.wrapping_mul(k as u64));
            assert_eq!(splitmix64(state), *want, "value {k}");
        }
    }

    /// SipHash-2-4 against the reference implementation's published vector: key bytes
    /// 00..0f, message bytes 00..0e (Aumasson & Bernstein, Appendix A), 0xa129ca6149be45e5.
    #[test]
    fn keyed_is_siphash_2_4() {
        use std::hash::Hasher;
        let k0 = u64::from_le_bytes([0, 1, 2, 3, 4, 5, 6, 7]);
        let k1 = u64::from_le_bytes([8, 9, 10, 11, 12, 13, 14, 15]);
        let mut h = siphasher::sip::SipHasher24::new_with_keys(k0, k1);
        h.write(&(0u8..15).collect::<Vec<u8>>());
        assert_eq!(h.finish(), 0xa129_ca61_49be_45e5);
        assert_eq!(keyed(5, 1, 2), keyed(5, 1, 2));
        assert_ne!(keyed(5, 1, 2), keyed(6, 1, 2));
        assert_ne!(keyed(5, 1, 2), keyed(5, 2, 1));
    }

    #[test]
    fn mix_is_splitmix64_at_the_streams_state() {
        assert_eq!(mix(0, 0), splitmix64(0));
        assert_eq!(mix(3, 5), splitmix64(3u64.wrapping_mul(GOLDEN) + 5));
        assert_ne!(mix(1, 0), mix(0, 1));
    }
}
