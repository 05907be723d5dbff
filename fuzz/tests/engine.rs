//! The engine finds what it claims to find: a panic behind a token, an oversize allocation,
//! and it leaves correct targets alone. Without these, a green fuzz test could mean a blind
//! engine.

use fuzz::{Outcome, Settings, Target};
use std::time::Duration;

#[global_allocator]
static ALLOCATOR: fuzz::alloc::Counting = fuzz::alloc::Counting;

fn settings(seconds: u64) -> Settings {
    Settings {
        budget: Duration::from_secs(seconds),
        findings_dir: std::env::temp_dir().join("drysim-fuzz-engine-test"),
        ..Settings::default()
    }
}

fn panics_on_boom(data: &[u8]) -> Outcome {
    if data.windows(4).any(|w| w == b"boom") {
        panic!("boom");
    }
    "ok".into()
}

fn allocates_by_first_byte(data: &[u8]) -> Outcome {
    // A length read from the input and trusted: 0xff -> 255 MiB.
    let mib = usize::from(data.first().copied().unwrap_or(0));
    let buffer = vec![0u8; mib << 20];
    format!("ok:{}", buffer.len().min(1))
}

fn never_fails(data: &[u8]) -> Outcome {
    match data.first() {
        None => "empty",
        Some(b) if b.is_ascii_alphabetic() => "letter",
        Some(_) => "other",
    }
    .into()
}

#[test]
fn a_panic_behind_a_dictionary_token_is_found_and_saved() {
    let target = Target {
        name: "engine_test_panic",
        run: panics_on_boom,
        dictionary: &[b"boom"],
        structured: None,
    };
    let finding = fuzz::fuzz(&target, &[b"hello".to_vec()], &settings(20)).unwrap_err();
    assert!(finding.what.contains("panic: boom"), "{finding}");
    assert!(finding.input.windows(4).any(|w| w == b"boom"));
    let saved = finding.saved.as_ref().expect("saved");
    assert_eq!(std::fs::read(saved).unwrap(), finding.input);
    let _ = std::fs::remove_file(saved);
}

#[test]
fn an_allocation_beyond_the_limit_is_a_finding() {
    let target = Target {
        name: "engine_test_alloc",
        run: allocates_by_first_byte,
        dictionary: &[],
        structured: None,
    };
    // A seed allocating 1 MiB is fine; a mutation of its first byte to >= 65 is not.
    let finding = fuzz::fuzz(&target, &[vec![1u8, 0, 0]], &settings(20)).unwrap_err();
    assert!(finding.what.contains("allocation of"), "{finding}");
    assert!(finding.input[0] > 64);
    if let Some(saved) = &finding.saved {
        let _ = std::fs::remove_file(saved);
    }
}

#[test]
fn a_correct_target_runs_the_whole_budget_without_a_finding() {
    let target = Target {
        name: "engine_test_clean",
        run: never_fails,
        dictionary: &[b"x"],
        structured: None,
    };
    let report = fuzz::fuzz(&target, &[Vec::new()], &settings(1)).unwrap();
    assert!(report.executions > 1000, "{report}");
    assert!(report.elapsed >= Duration::from_secs(1));
    assert!(report.outcomes >= 3, "{report}");
}
