//! The exchange loop carries every value exactly, in order, in both coupling modes.

use integration_tests::*;

fn verified(out: &std::path::Path, name: &str, what: &str) -> u64 {
    let log = peer_log(out, name);
    let line = log
        .lines()
        .find(|l| l.contains("verified ") && l.contains(what))
        .unwrap_or_else(|| panic!("{name} did not report its check:\n{log}"));
    let after = &line[line.find("verified ").expect("marker") + 9..];
    after
        .split_whitespace()
        .next()
        .and_then(|n| n.parse().ok())
        .expect("count")
}

fn run_and_check(particles: usize, steps: u64, mode: &'static str) {
    let fixture = Fixture::new(particles);
    let config = fixture.config(&Setup {
        mode,
        max_steps: steps,
        ..Setup::default()
    });
    let run_id = unique_run_id("exchange");
    let finished = run_orchestrator(&config, &fixture.out(), &run_id);
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    let out = fixture.out();
    // No step lost, repeated or reordered: the log holds 0..steps exactly once, in order.
    assert_eq!(completed_steps(&out), (0..steps).collect::<Vec<_>>());
    // Every force value was checked against what the PNM wrote, on the DEM side.
    let n3 = particles as u64 * 3;
    assert_eq!(verified(&out, "dem-proc", "force values"), n3 * steps);
    // Positions come back only in two-way mode, before every step but the first.
    let positions = if mode == "two-way" {
        n3 * (steps - 1)
    } else {
        0
    };
    assert_eq!(verified(&out, "pnm-proc", "position values"), positions);
    let run = std::fs::read_to_string(out.join("run.json")).expect("run.json");
    assert!(run.contains("\"status\": \"completed\""), "{run}");
    assert!(
        protocol::resources::leftovers(&protocol::services::RunId::new(&run_id).expect("id"))
            .is_empty()
    );
}

#[test]
fn ten_thousand_two_way_steps_with_ten_thousand_particles() {
    run_and_check(10_000, 10_000, "two-way");
}

#[test]
fn one_million_particles_twenty_steps_each_way() {
    run_and_check(1_000_000, 20, "two-way");
}

#[test]
fn one_way_sends_no_positions() {
    run_and_check(1_000, 50, "one-way");
}

#[test]
fn broken_bonds_reach_bonds_csv() {
    let fixture = Fixture::new(10);
    let config = fixture.config(&Setup {
        max_steps: 2_000,
        ..Setup::default()
    });
    let finished = run_orchestrator(&config, &fixture.out(), &unique_run_id("bonds"));
    assert_eq!(finished.code, Some(0), "{}", finished.stderr);
    let bonds = std::fs::read_to_string(fixture.out().join("bonds.csv")).expect("bonds.csv");
    let rows: Vec<&str> = bonds.lines().skip(1).collect();
    // test-dem breaks one bond at steps 999 and 1999.
    assert_eq!(rows.len(), 2, "{bonds}");
    assert!(
        rows[0].starts_with("999,") && rows[0].contains(",0,0,1,shear,"),
        "{}",
        rows[0]
    );
    assert!(
        rows[1].starts_with("1999,") && rows[1].contains(",1,1,2,shear,"),
        "{}",
        rows[1]
    );
}

#[test]
fn two_runs_at_the_same_time_do_not_interfere() {
    let handles: Vec<_> = (0..2)
        .map(|k| {
            std::thread::spawn(move || {
                let fixture = Fixture::new(500 + k);
                let config = fixture.config(&Setup {
                    max_steps: 2_000,
                    ..Setup::default()
                });
                let finished =
                    run_orchestrator(&config, &fixture.out(), &unique_run_id("concurrent"));
                assert_eq!(finished.code, Some(0), "{}", finished.stderr);
                assert_eq!(completed_steps(&fixture.out()).len(), 2_000);
                assert_eq!(
                    verified(&fixture.out(), "dem-proc", "force values"),
                    (500 + k as u64) * 3 * 2_000
                );
            })
        })
        .collect();
    for h in handles {
        h.join().expect("run thread");
    }
}
