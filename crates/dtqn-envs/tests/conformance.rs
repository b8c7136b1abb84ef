//! Replays the recorded episodes of the original Python environments.

mod common;

use dtqn_envs::conformance::replay_jsonl;
use std::io::Read;

fn gz(name: &str) -> String {
    let path = common::manifest_dir().join(format!("tests/data/{name}.jsonl.gz"));
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(&path).unwrap())
        .read_to_string(&mut text)
        .unwrap();
    text
}

fn check(name: &str, expected_episodes: usize) {
    let report = replay_jsonl(&gz(name)).unwrap();
    assert_eq!(report.episodes, expected_episodes);
    assert_eq!(report.failed(), 0, "{name}: {:?}", report.first_failure);
    // When the full shared data is beside the checkout, replay it too.
    let shared = common::manifest_dir().join(format!("../../../shared/conformance/{name}.jsonl"));
    if let Ok(text) = std::fs::read_to_string(shared) {
        let r = replay_jsonl(&text).unwrap();
        assert_eq!(r.failed(), 0, "{name} (shared): {:?}", r.first_failure);
    }
}

#[test]
fn memory_cards_replays_every_recorded_episode() {
    check("memory_cards_5", 120);
}

#[test]
fn heavenhell_replays_every_recorded_episode() {
    check("heavenhell_3", 104);
}

#[test]
fn a_tampered_recording_fails_and_names_the_field() {
    let text = gz("heavenhell_3");
    let first = text.lines().next().unwrap().replacen("\"r\":0.0", "\"r\":0.5", 1);
    let report = replay_jsonl(&first).unwrap();
    assert_eq!(report.failed(), 1);
    assert!(report.first_failure.unwrap().contains("step 0: r: expected 0.5, got 0.0"));
}

#[test]
fn hallway_replays_every_recorded_episode() {
    // Stochastic: each step's sampled next state and observation are taken from the recording
    // after checking they have nonzero probability.
    check("hallway", 104);
}

#[test]
fn car_flag_replays_every_recorded_episode_bit_for_bit() {
    check("car_flag", 96);
}

#[test]
fn gridverse_memory_replays_every_recorded_episode() {
    check("gv_memory_5x5", 100);
    check("gv_memory_7x7", 100);
    check("gv_memory_9x9", 100);
}

#[test]
fn gridverse_four_rooms_replays_every_recorded_episode() {
    check("gv_memory_four_rooms_7x7", 100);
}
