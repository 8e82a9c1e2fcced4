//! Which planner serves what, when several serve one prefix: rendezvous
//! (highest random weight) hashing, so that every client and every planner
//! that sees the same live planners picks the same one, and losing a
//! planner moves only the keys it had.
//!
//! The weight of planner `p` for key `k` is `splitmix64(fnv1a64(k ++
//! [0xff] ++ p))` over the UTF-8 bytes (FNV-1a 64: offset basis
//! 0xcbf29ce484222325, prime 0x100000001b3; splitmix64's finaliser: `z ^=
//! z >> 30; z *= 0xbf58476d1ce4e5b9; z ^= z >> 27; z *= 0x94d049bb133111eb;
//! z ^= z >> 31`, wrapping). The highest weight serves; ties (never seen)
//! go to the smaller id. docs/protocol.md gives the same recipe for
//! clients in other languages.

/// The rendezvous weight of `planner` for `key`.
///
/// ```
/// use flatland_proto::route::weight;
/// assert_ne!(weight("stream-1", "a"), weight("stream-1", "b"));
/// assert_eq!(weight("stream-1", "a"), weight("stream-1", "a"));
/// ```
pub fn weight(key: &str, planner: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    };
    key.bytes().for_each(&mut eat);
    eat(0xff);
    planner.bytes().for_each(&mut eat);
    let mut z = h;
    z ^= z >> 30;
    z = z.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z ^= z >> 27;
    z = z.wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// `planners` in the order they serve `key`: the first serves it, the
/// next takes over when the first is gone or refuses.
pub fn rank<'a, I>(key: &str, planners: I) -> Vec<&'a str>
where
    I: IntoIterator<Item = &'a str>,
{
    let mut v: Vec<(u64, &str)> = planners.into_iter().map(|p| (weight(key, p), p)).collect();
    v.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(b.1)));
    v.dedup_by(|a, b| a.1 == b.1);
    v.into_iter().map(|(_, p)| p).collect()
}

/// The planner that serves `key`, or `None` with no planner.
pub fn owner<'a, I>(key: &str, planners: I) -> Option<&'a str>
where
    I: IntoIterator<Item = &'a str>,
{
    planners
        .into_iter()
        .map(|p| (weight(key, p), p))
        .max_by(|a, b| a.0.cmp(&b.0).then(b.1.cmp(a.1)))
        .map(|(_, p)| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_owner_is_the_first_of_the_rank_and_losing_one_moves_only_its_keys() {
        let all = ["p0", "p1", "p2"];
        let mut moved = 0;
        let mut counts = [0usize; 3];
        for i in 0..3000 {
            let k = format!("stream-{i}");
            let r = rank(&k, all);
            assert_eq!(r.len(), 3);
            assert_eq!(owner(&k, all), Some(r[0]));
            counts[all.iter().position(|p| *p == r[0]).unwrap()] += 1;
            // Without p1 the owner is the same unless it was p1, and then
            // it is p1's runner-up.
            let without = owner(&k, ["p0", "p2"]).unwrap();
            if r[0] == "p1" {
                assert_eq!(without, r[1]);
                moved += 1;
            } else {
                assert_eq!(without, r[0]);
            }
        }
        // Spread: each of three gets a third, within a few percent.
        assert!(counts.iter().all(|c| (900..1100).contains(c)), "{counts:?}");
        assert_eq!(moved, counts[1]);
    }

    #[test]
    fn fixed_values_for_other_languages() {
        // docs/protocol.md quotes these (computed there by a Python port
        // of the recipe): a port must agree.
        assert_eq!(weight("rig/sim", "p0"), 0xfc04_35cb_a093_19fc);
        assert_eq!(weight("rig/sim", "p1"), 0x4919_eeb3_c173_b673);
        assert_eq!(weight("stream-1", "a"), 0x5511_8821_c719_6375);
        assert_eq!(owner("rig/sim", ["p1", "p0"]), Some("p0"));
        assert_eq!(owner("rig/sim", std::iter::empty()), None);
        assert_eq!(rank("k", ["a", "a", "b"]).len(), 2);
    }
}
