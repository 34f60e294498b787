//! Shared helpers of the fuzz targets: numbers that reach both the edges and the inside of
//! the accepted ranges, and the snapshot checksum.

use arbitrary::{Result, Unstructured};

/// Values that break naive range checks.
const SPECIAL: [f64; 14] = [
    0.0,
    -0.0,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MIN_POSITIVE,
    5e-324,
    f64::MAX,
    f64::MIN,
    1e-300,
    1e300,
    -1.0,
    1.0,
    f64::EPSILON,
];

/// A number near `nominal` most of the time (so that validation often passes and the
/// simulation runs), else a special value or any bit pattern.
pub fn num(u: &mut Unstructured<'_>, nominal: f64) -> Result<f64> {
    Ok(match u.int_in_range(0u8..=7)? {
        0 => nominal,
        1 | 2 => {
            // nominal × 2^(k/4), k in [-64, 63]: factors from 1.5e-5 to 5.6e4.
            let k: i8 = u.int_in_range(-64..=63)?;
            nominal * 2f64.powf(f64::from(k) / 4.0)
        }
        3 => nominal * u.int_in_range(0u16..=1000)? as f64 / 1000.0,
        4 => -nominal,
        5 => SPECIAL[u.choose_index(SPECIAL.len())?],
        _ => f64::from_bits(u.arbitrary()?),
    })
}

/// FNV-1a, 64 bits, as the snapshot format ends with (src/env/snapshot.rs).
#[allow(dead_code)]
pub fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, &b| (hash ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// `body` with its checksum appended, so that a fuzzed snapshot reaches the field checks.
#[allow(dead_code)]
pub fn with_checksum(mut body: Vec<u8>) -> Vec<u8> {
    let sum = checksum(&body);
    body.extend_from_slice(&sum.to_le_bytes());
    body
}
