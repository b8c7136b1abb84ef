//! Fuzzing the CSV readers: a valid `results.csv` (ours and the reference's) cut, bit-flipped or
//! with a field replaced by a hostile value, and random bytes, give `Ok` or `Err` from every
//! reader — never a panic — and `read_eval_log` never returns a log it would plot wrongly.

use dtqn_analysis::{EvalRecord, LossRecord, read_csv, read_eval_log, truncate_csv_after_step};
use proptest::prelude::*;

const OURS: &str = "step,success_rate,return,episode_length,hours,mean_success_rate,mean_return,mean_episode_length\n\
0,0.1,-0.8,21,0.01,0.1,-0.8,21\n1000,0.5,0,5000,0.02,0.3,-0.4,2510.5\n2000,1,1,15,0.03,0.53,0.07,1678.7\n";
const REFERENCE: &str = "Step,Success Rate,Return,Episode Length,Hours,Mean Success Rate,Mean Return,Mean Episode Length\n\
1,0.0,0.0,5000.0,0.01,0.0,0.0,5000.0\n1001,0.1,-0.8,31.0,0.02,0.05,-0.4,2515.5\n";

/// Every reader on `bytes`; what `read_eval_log` accepts must be plottable.
fn read_all(bytes: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("results.csv");
    std::fs::write(&p, bytes).unwrap();
    let _ = read_csv::<EvalRecord>(&p);
    let _ = read_csv::<LossRecord>(&p);
    for reference in [false, true] {
        if let Ok(rows) = read_eval_log(&p, reference) {
            assert!(!rows.is_empty());
            assert!(rows.windows(2).all(|w| w[0].step < w[1].step));
            assert!(
                rows.iter().all(|r| r.success_rate.is_finite() && r.mean_success_rate.is_finite())
            );
        }
    }
    let _ = truncate_csv_after_step(&p, 1000);
}

fn base() -> impl Strategy<Value = &'static str> {
    prop_oneof![Just(OURS), Just(REFERENCE)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        read_all(&bytes);
    }

    #[test]
    fn cut_and_flipped_logs_never_panic(
        file in base(),
        cut in 0.0f64..=1.0,
        flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 0..4),
    ) {
        let mut bytes = file.as_bytes()[..(file.len() as f64 * cut) as usize].to_vec();
        for (i, bit) in flips {
            if !bytes.is_empty() {
                let i = i.index(bytes.len());
                bytes[i] ^= 1 << bit;
            }
        }
        read_all(&bytes);
    }

    #[test]
    fn hostile_fields_never_panic(
        file in base(),
        which in any::<prop::sample::Index>(),
        value in prop_oneof![
            Just("NaN"), Just("inf"), Just("-inf"), Just("1e400"), Just("-1"),
            Just("18446744073709551616"), Just(""), Just("\"quoted\""), Just("0,0"),
        ],
    ) {
        let mut fields: Vec<String> = Vec::new();
        let lines: Vec<&str> = file.lines().collect();
        for l in &lines[1..] {
            fields.extend(l.split(',').map(str::to_string));
        }
        let i = which.index(fields.len());
        fields[i] = value.to_string();
        let width = lines[0].split(',').count();
        let mut text = format!("{}\n", lines[0]);
        for row in fields.chunks(width) {
            text.push_str(&row.join(","));
            text.push('\n');
        }
        read_all(text.as_bytes());
    }
}
