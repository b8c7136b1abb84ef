//! Fuzzing the `.pomdp` parser: random text, and the real HeavenHell and Hallway files cut,
//! bit-flipped or with a number replaced by a huge or hostile one, give `Ok` or `Err` — never a
//! panic, an abort or an allocation beyond the parser's bounds.

use dtqn_envs::Environment;
use dtqn_envs::pomdp::{HALLWAY, HEAVENHELL_3, PomdpEnv, parse_pomdp};
use proptest::prelude::*;
use std::sync::Arc;

/// Parses `text`; when it parses, an environment built from it must reset and step too.
fn parse_and_step(text: &str) {
    if let Ok(model) = parse_pomdp(text) {
        let mut env = PomdpEnv::new("fuzz", Arc::new(model));
        env.reset(Some(1));
        let n = env.spec().n_actions;
        for a in 0..n.min(4) {
            if env.step(a).map(|s| s.done()).unwrap_or(true) {
                env.reset(None);
            }
        }
    }
}

fn base() -> impl Strategy<Value = &'static str> {
    prop_oneof![Just(HEAVENHELL_3), Just(HALLWAY)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn random_text_never_panics(text in "\\PC{0,400}") {
        // Random text is no POMDP (it lacks the required declarations).
        prop_assert!(parse_pomdp(&text).is_err());
    }

    #[test]
    fn truncated_files_never_panic(file in base(), cut in 0.0f64..1.0) {
        let mut at = (file.len() as f64 * cut) as usize;
        while !file.is_char_boundary(at) {
            at -= 1;
        }
        parse_and_step(&file[..at]);
    }

    #[test]
    fn flipped_bytes_never_panic(file in base(), flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..6)) {
        let mut bytes = file.as_bytes().to_vec();
        for (i, bit) in flips {
            let i = i.index(bytes.len());
            bytes[i] ^= 1 << bit;
        }
        parse_and_step(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn hostile_numbers_never_panic(
        file in base(),
        which in any::<prop::sample::Index>(),
        value in prop_oneof![
            Just("18446744073709551615".to_string()),
            Just("-1".to_string()),
            Just("1e308".to_string()),
            Just("NaN".to_string()),
            Just("inf".to_string()),
            Just("99999999999".to_string()),
            (0u64..200_000).prop_map(|n| n.to_string()),
        ],
    ) {
        // Replace one whitespace-separated number of the file.
        let words: Vec<&str> = file.split_inclusive(char::is_whitespace).collect();
        let numeric: Vec<usize> = (0..words.len())
            .filter(|&i| words[i].trim().parse::<f64>().is_ok())
            .collect();
        let i = numeric[which.index(numeric.len())];
        let mut text = String::new();
        for (j, w) in words.iter().enumerate() {
            if j == i {
                text.push_str(&value);
                text.push_str(&w[w.trim_end().len()..]);
            } else {
                text.push_str(w);
            }
        }
        parse_and_step(&text);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The declarations themselves replaced by hostile values (counts far beyond memory, zero,
    /// negative, a discount outside [0, 1]).
    #[test]
    fn hostile_declarations_never_panic(
        file in base(),
        key in prop_oneof![Just("states"), Just("actions"), Just("observations"), Just("discount")],
        value in prop_oneof![
            Just("18446744073709551615"),
            Just("100000000"),
            Just("0"),
            Just("-3"),
            Just("7"),
            Just("1e400"),
        ],
    ) {
        let text: String = file
            .lines()
            .map(|l| {
                if l.trim_start().starts_with(&format!("{key}:")) {
                    format!("{key}: {value}\n")
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        parse_and_step(&text);
    }
}
