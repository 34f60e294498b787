//! How a Gymnasium seed becomes an env's native seed, without Python.
//!
//! `KrangBalanceEnv.reset(seed=s)` seeds its `np_random` as Gymnasium does
//! (`gymnasium.utils.seeding.np_random(s)`: NumPy's `SeedSequence(s)` feeding a `PCG64`) and
//! draws the native generator's seed from it (`integers(0, 2**64, dtype=uint64)`, the first
//! 64-bit output of the PCG64). [`native_seed`] reproduces exactly that chain, so that a batch
//! can seed 65 536 envs in a few milliseconds and env `i` still gets the very stream the single
//! env gets from seed `s + i` (the tests compare it with NumPy bit for bit over many seeds).
//!
//! Reproducing NumPy, rather than deriving the native seed from the integer directly, keeps
//! every seeded result the package has published (evaluations, comparisons, tuned gains)
//! unchanged, and keeps the single env an ordinary Gymnasium env whose `np_random` is the
//! source of its randomness. The constants and steps are those of NumPy's
//! `numpy/random/bit_generator.pyx` (`SeedSequence`, pool size 4) and `pcg64.h` (PCG64 XSL-RR).

/// Words of `SeedSequence`'s entropy pool (NumPy's `DEFAULT_POOL_SIZE`).
const POOL_SIZE: usize = 4;
const INIT_A: u32 = 0x43b0_d7e5;
const MULT_A: u32 = 0x931e_8875;
const INIT_B: u32 = 0x8b51_f9dd;
const MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const XSHIFT: u32 = 16;

/// PCG64's 128-bit LCG multiplier (`PCG_DEFAULT_MULTIPLIER_128`).
const PCG_MULTIPLIER: u128 = (2_549_297_995_355_413_924_u128 << 64) | 4_865_540_595_714_422_341_u128;

/// The native seed that `KrangBalanceEnv.reset(seed=seed)` gives its env: the first 64-bit
/// output of `PCG64(SeedSequence(seed))`.
pub fn native_seed(seed: u64) -> u64 {
    let state = seed_sequence_state(seed);
    let mut pcg = Pcg64::new(
        (u128::from(state[0]) << 64) | u128::from(state[1]),
        (u128::from(state[2]) << 64) | u128::from(state[3]),
    );
    pcg.next_u64()
}

/// `SeedSequence(seed).generate_state(4, uint64)`: what `PCG64` is seeded with.
fn seed_sequence_state(seed: u64) -> [u64; 4] {
    let pool = entropy_pool(seed);
    let mut hash_const = INIT_B;
    let mut words = [0u32; 2 * POOL_SIZE];
    for (i, word) in words.iter_mut().enumerate() {
        let mut value = pool[i % POOL_SIZE];
        value ^= hash_const;
        hash_const = hash_const.wrapping_mul(MULT_B);
        value = value.wrapping_mul(hash_const);
        value ^= value >> XSHIFT;
        *word = value;
    }
    // uint32 words viewed as little-endian uint64, as NumPy does for every byte order.
    std::array::from_fn(|i| u64::from(words[2 * i]) | (u64::from(words[2 * i + 1]) << 32))
}

/// The mixed entropy pool of `SeedSequence(seed)` (no spawn key).
fn entropy_pool(seed: u64) -> [u32; POOL_SIZE] {
    // The integer as little-endian uint32 words, without leading zero words (0 is one word).
    let low = seed as u32;
    let high = (seed >> 32) as u32;
    let entropy: &[u32] = if high == 0 { &[low] } else { &[low, high] };
    let mut hash_const = INIT_A;
    let mut hashmix = |value: u32| {
        let mut value = value ^ hash_const;
        hash_const = hash_const.wrapping_mul(MULT_A);
        value = value.wrapping_mul(hash_const);
        value ^ (value >> XSHIFT)
    };
    let mut pool = [0u32; POOL_SIZE];
    for (i, word) in pool.iter_mut().enumerate() {
        *word = hashmix(entropy.get(i).copied().unwrap_or(0));
    }
    for src in 0..POOL_SIZE {
        for dst in 0..POOL_SIZE {
            if src != dst {
                pool[dst] = mix(pool[dst], hashmix(pool[src]));
            }
        }
    }
    // At most two entropy words: none is left over past the pool.
    pool
}

fn mix(x: u32, y: u32) -> u32 {
    let result = MIX_MULT_L.wrapping_mul(x).wrapping_sub(MIX_MULT_R.wrapping_mul(y));
    result ^ (result >> XSHIFT)
}

/// NumPy's `PCG64`: a 128-bit LCG with the XSL-RR output function.
struct Pcg64 {
    state: u128,
    increment: u128,
}

impl Pcg64 {
    /// `pcg64_set_seed`: `pcg_setseq_128_srandom_r(initstate, initseq)`.
    fn new(initial_state: u128, sequence: u128) -> Self {
        let mut pcg = Pcg64 { state: 0, increment: (sequence << 1) | 1 };
        pcg.advance();
        pcg.state = pcg.state.wrapping_add(initial_state);
        pcg.advance();
        pcg
    }

    fn advance(&mut self) {
        self.state = self.state.wrapping_mul(PCG_MULTIPLIER).wrapping_add(self.increment);
    }

    fn next_u64(&mut self) -> u64 {
        self.advance();
        let folded = ((self.state >> 64) as u64) ^ (self.state as u64);
        folded.rotate_right((self.state >> 122) as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_numpy_for_a_few_known_seeds() {
        // `int(np.random.Generator(np.random.PCG64(np.random.SeedSequence(s)))
        //     .integers(0, 2**64, dtype=np.uint64))`, NumPy 2.x; the pytest suite checks
        // thousands more against NumPy itself.
        for (seed, expected) in KNOWN {
            assert_eq!(native_seed(seed), expected, "seed {seed}");
        }
    }

    const KNOWN: [(u64, u64); 8] = [
        (0, 11_749_869_230_777_074_271),
        (1, 9_441_442_522_235_856_127),
        (42, 14_276_969_152_011_380_360),
        (123, 12_587_170_189_557_361_101),
        (4_294_967_295, 4_647_538_520_743_280_031),
        (4_294_967_296, 16_412_783_775_159_424_549),
        (9_223_372_036_854_788_153, 9_116_129_000_838_757_916),
        (18_446_744_073_709_551_615, 12_544_278_110_101_001_871),
    ];
}
