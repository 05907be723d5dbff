//! The catalogue of refused inputs and failures, docs/errors.md, as a table: every entry runs
//! through the real binary, which must exit with the entry's code and name the problem. The
//! test also reads docs/errors.md: each of its entries must be here with the same exit code,
//! and each name the test looks for must appear in the entry's row, so the catalogue cannot
//! drift from what the binaries say.

use integration_tests::{
    mono37_config, newest_checkpoint, unique_run_id, workspace_binary, Fixture, Setup,
};
use protocol::checkpoint;
use protocol::exit_code;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// How a binary ended: its exit code (None if killed) and its standard error.
struct Ended {
    code: Option<i32>,
    stderr: String,
}

fn run(mut cmd: Command) -> Ended {
    let out = cmd
        .env("DRYSIM_LOG", "info")
        .output()
        .expect("start the binary");
    Ended {
        code: out.status.code(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// The files the entries refuse, in one scratch directory, and a good network directory
/// written by `pnm-proc network`.
struct Inputs {
    dir: tempfile::TempDir,
    /// A finished run with checkpoints, for the `--resume` entries ([`Inputs::resumable`]).
    resumable: OnceLock<PathBuf>,
}

const GOOD_PACKING: &str = "id,x,y,z,radius\n0,0.001,0.001,0.001,0.0005\n1,0.002,0.001,0.001,0.0005\n2,0.0015,0.0019,0.001,0.0005\n";

impl Inputs {
    fn new() -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        let files: &[(&str, &str)] = &[
            ("good.csv", GOOD_PACKING),
            ("empty.csv", ""),
            ("header.csv", "x,y\n"),
            ("fields.csv", "id,x,y,z,radius\n0,1,2,3\n"),
            ("text.csv", "id,x,y,z,radius\n0,1,abc,3,1\n"),
            ("order.csv", "id,x,y,z,radius\n5,1,2,3,1\n"),
            ("nan.csv", "id,x,y,z,radius\n0,1,2,NaN,1\n"),
            ("radius.csv", "id,x,y,z,radius\n0,1,2,3,-1\n"),
            ("none.csv", "id,x,y,z,radius\n"),
            ("empty.toml", ""),
            ("box.toml", "[network]\nbox_min = [0.0, 0.0, 0.0]\nbox_max = [0.0016, 0.003, 0.003]\n"),
            ("bl.toml", "[network]\nboundary_layer_packing = \"nowhere.csv\"\n"),
            ("bad.toml", "[run\nname = 1"),
            ("key.toml", "[drying]\nprofile_slicez = 3\n"),
            ("type.toml", "[coupling]\nmax_steps = \"ten\"\n"),
            ("range.toml", "[drying]\nprofile_slices = 0\n"),
            ("slices.toml", "[drying]\nprofile_slices = 1000000000000\n"),
            ("particles.toml", "[packing]\nparticles = 0\n"),
            (
                "fraction.toml",
                "[packing]\ndistribution = \"bidisperse\"\nfine_volume_fraction = 1e-9\n",
            ),
            ("run.toml", "[run]\npacking = \"good.csv\"\n"),
            ("run-nopacking.toml", "[run]\npacking = \"nowhere.csv\"\n"),
            ("run-bl.toml", "[run]\npacking = \"good.csv\"\n[network]\nboundary_layer_packing = \"nowhere.csv\"\n"),
            ("notanetwork/network.bin", "id,x,y,z\n"),
            ("taken/run.json", "{}\n"),
        ];
        for (name, text) in files {
            let path = dir.path().join(name);
            std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
            std::fs::write(path, text).expect("write input");
        }
        let this = Self {
            dir,
            resumable: OnceLock::new(),
        };
        let built = run(this.pnm(&["network", "--packing", "good.csv", "--out", "net"]));
        assert_eq!(built.code, Some(0), "pnm-proc network: {}", built.stderr);
        let bin = std::fs::read(this.path("net/network.bin")).expect("network.bin");
        // Another version, cut in half, three bytes too many; and a network whose main sphere
        // count exceeds its spheres (fuzz/regressions/network_file) or without ambient pores.
        let mut version = bin.clone();
        version[8..12].copy_from_slice(&7u32.to_le_bytes());
        let regressions = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz");
        let inconsistent = std::fs::read(
            regressions.join("regressions/network_file/main-sphere-count-beyond-spheres.bin"),
        )
        .expect("regression input");
        let no_ambient =
            std::fs::read(regressions.join("corpus/network_file/mono6-no-boundary-layer.bin"))
                .expect("corpus input");
        let variants: [(&str, Vec<u8>); 5] = [
            ("version", version),
            ("truncated", bin[..bin.len() / 2].to_vec()),
            ("trailing", [bin.as_slice(), b"xyz"].concat()),
            ("inconsistent", inconsistent),
            ("noambient", no_ambient),
        ];
        for (name, bytes) in variants {
            let path = this.path(name).join("network.bin");
            std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
            std::fs::write(path, bytes).expect("write network");
        }
        this
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn binary(&self, name: &str, args: &[&str]) -> Command {
        let mut cmd = Command::new(workspace_binary(name));
        cmd.args(args).current_dir(self.dir.path());
        cmd
    }

    fn pnm(&self, args: &[&str]) -> Command {
        self.binary("pnm-proc", args)
    }

    fn network(&self, packing: &str, config: Option<&str>) -> Ended {
        let mut args = vec!["network", "--packing", packing, "--out", "out-net"];
        if let Some(config) = config {
            args.extend(["--config", config]);
        }
        run(self.pnm(&args))
    }

    fn dry(&self, network: &str, config: &str) -> Ended {
        run(self.pnm(&[
            "dry",
            "--network",
            network,
            "--config",
            config,
            "--out",
            "out-dry",
        ]))
    }

    /// A copy (`name`) of a finished Mono 37 run (one-way, 6 steps, real pnm-proc, test-dem
    /// with checkpoints behind the wrapper `dem.sh`) whose newest checkpoint is after 6 steps.
    /// The run is made once; the copies are edited by the `--resume` entries.
    fn resumable(&self, name: &str) -> PathBuf {
        let finished = self.resumable.get_or_init(|| {
            let wrapper = self.path("dem.sh");
            write_dem_wrapper(&wrapper);
            let overrides = format!(
                "[coupling]\nmode = \"one-way\"\nmax_steps = 6\n\
                 [processes.dem]\nprogram = {:?}\nargs = []\n\
                 [output]\ncheckpoint_every_steps = 2\ncheckpoint_every_s = 0.0\n",
                wrapper.display().to_string()
            );
            let config = mono37_config(self.dir.path(), "resumable", &overrides);
            let out = self.path("resumable");
            let done = self.orchestrator(&[
                "run",
                &config.display().to_string(),
                "--out",
                &out.display().to_string(),
            ]);
            assert_eq!(done.code, Some(0), "the run to resume: {}", done.stderr);
            out
        });
        let copy = self.path(name);
        let status = Command::new("cp")
            .arg("-a")
            .arg(finished)
            .arg(&copy)
            .status()
            .expect("cp");
        assert!(status.success());
        copy
    }

    /// `orchestrator run [config] --resume <dir>`.
    fn resume(&self, dir: &Path, config: Option<&Path>) -> Ended {
        run(self.resume_command(dir, config))
    }

    fn resume_command(&self, dir: &Path, config: Option<&Path>) -> Command {
        let mut cmd = self.binary("orchestrator", &["run"]);
        cmd.args(config)
            .arg("--resume")
            .arg(dir)
            .args(["--run-id", &unique_run_id("errors")]);
        cmd
    }

    fn orchestrator(&self, args: &[&str]) -> Ended {
        let id = unique_run_id("errors");
        let mut all = args.to_vec();
        if args.first() == Some(&"run") && !args.contains(&"--run-id") {
            all.extend(["--run-id", &id]);
        }
        run(self.binary("orchestrator", &all))
    }
}

/// Set for a resume whose DEM (the wrapper of [`write_dem_wrapper`]) lacks the checkpoint
/// capability.
const NO_CHECKPOINTS: &str = "DRYSIM_TEST_DEM_NO_CHECKPOINTS";

/// Writes the DEM wrapper of [`Inputs::resumable`]: `test-dem` with the checkpoint capability,
/// without it when [`NO_CHECKPOINTS`] is set (the environment is not part of the config, so
/// the config digest stays).
fn write_dem_wrapper(path: &Path) {
    let dem = workspace_binary("test-dem").display().to_string();
    let script = format!(
        "#!/bin/sh\nif [ -n \"${NO_CHECKPOINTS}\" ]; then exec {dem:?} --echo-packing \"$@\"; fi\nexec {dem:?} --checkpoints --echo-packing \"$@\"\n"
    );
    std::fs::write(path, script).expect("wrapper");
    let status = Command::new("chmod")
        .arg("+x")
        .arg(path)
        .status()
        .expect("chmod");
    assert!(status.success());
}

/// Rewrites the state file `name` of the newest checkpoint of `out` with `edit` applied to
/// its header, with a correct digest.
fn edit_header(out: &Path, name: &str, edit: fn(&mut checkpoint::StateHeader)) {
    let path = newest_checkpoint(out).join(name);
    let (mut header, payload) = checkpoint::read(&path).expect("a state file");
    edit(&mut header);
    std::fs::write(&path, checkpoint::encode(&header, &payload)).expect("rewrite");
}

/// Changes the bytes of the state file `name` of the newest checkpoint of `out`.
fn edit_bytes(out: &Path, name: &str, edit: fn(&mut Vec<u8>)) {
    let path = newest_checkpoint(out).join(name);
    let mut bytes = std::fs::read(&path).expect("a state file");
    edit(&mut bytes);
    std::fs::write(&path, bytes).expect("rewrite");
}

/// A coupled run of the test peers (10 particles) with `setup`'s fault flags.
fn coupled(setup: Setup) -> Ended {
    let fixture = Fixture::new(10);
    let config = fixture.config(&setup);
    let finished =
        integration_tests::run_orchestrator(&config, &fixture.out(), &unique_run_id("errors"));
    Ended {
        code: finished.code,
        stderr: finished.stderr,
    }
}

fn flags(args: &[&str]) -> Vec<String> {
    args.iter().map(|a| a.to_string()).collect()
}

/// One catalogue entry.
struct Case {
    id: &'static str,
    code: u8,
    /// What the message must name (each appears in the entry's row of docs/errors.md).
    needles: &'static [&'static str],
    run: fn(&Inputs) -> Ended,
}

const CASES: &[Case] = &[
    Case {
        id: "E01",
        code: exit_code::INPUT,
        needles: &["cannot read packing file", "nowhere.csv"],
        run: |i| i.network("nowhere.csv", None),
    },
    Case {
        id: "E02",
        code: exit_code::INPUT,
        needles: &["empty.csv", "packing file is empty"],
        run: |i| i.network("empty.csv", None),
    },
    Case {
        id: "E03",
        code: exit_code::INPUT,
        needles: &["header.csv", "packing header is"],
        run: |i| i.network("header.csv", None),
    },
    Case {
        id: "E04",
        code: exit_code::INPUT,
        needles: &["packing row 2", "expected 5 fields", "found 4"],
        run: |i| i.network("fields.csv", None),
    },
    Case {
        id: "E05",
        code: exit_code::INPUT,
        needles: &["packing row 2", "is not a number"],
        run: |i| i.network("text.csv", None),
    },
    Case {
        id: "E06",
        code: exit_code::INPUT,
        needles: &["packing row 2", "id 5 out of order, expected 0"],
        run: |i| i.network("order.csv", None),
    },
    Case {
        id: "E07",
        code: exit_code::INPUT,
        needles: &["nan.csv row 2", "z is not finite"],
        run: |i| i.network("nan.csv", None),
    },
    Case {
        id: "E08",
        code: exit_code::INPUT,
        needles: &["radius.csv row 2", "radius -1 must be > 0"],
        run: |i| i.network("radius.csv", None),
    },
    Case {
        id: "E09",
        code: exit_code::INPUT,
        needles: &["none.csv", "packing has no spheres"],
        run: |i| i.network("none.csv", None),
    },
    Case {
        id: "E10",
        code: exit_code::INPUT,
        needles: &["packing row 3 (particle 1)", "outside the box"],
        run: |i| i.network("good.csv", Some("box.toml")),
    },
    Case {
        id: "E11",
        code: exit_code::CONFIG,
        needles: &["boundary_layer_packing", "nowhere.csv not found"],
        run: |i| i.network("good.csv", Some("bl.toml")),
    },
    Case {
        id: "E12",
        code: exit_code::CONFIG,
        needles: &["invalid config bad.toml", "TOML parse error at line 1"],
        run: |i| i.network("good.csv", Some("bad.toml")),
    },
    Case {
        id: "E13",
        code: exit_code::CONFIG,
        needles: &["key.toml", "unknown field", "profile_slicez"],
        run: |i| i.network("good.csv", Some("key.toml")),
    },
    Case {
        id: "E14",
        code: exit_code::CONFIG,
        needles: &["type.toml", "invalid type: string \"ten\", expected u64"],
        run: |i| i.network("good.csv", Some("type.toml")),
    },
    Case {
        id: "E15",
        code: exit_code::CONFIG,
        needles: &["drying.profile_slices", "= 0"],
        run: |i| i.network("good.csv", Some("range.toml")),
    },
    Case {
        id: "E16",
        code: exit_code::CONFIG,
        needles: &["drying.profile_slices", "must be 1 ..= 10000"],
        run: |i| i.dry("net", "slices.toml"),
    },
    Case {
        id: "E17",
        code: exit_code::CONFIG,
        needles: &["cannot read config file", "nowhere.toml"],
        run: |i| i.network("good.csv", Some("nowhere.toml")),
    },
    Case {
        id: "E18",
        code: exit_code::INPUT,
        needles: &["nonet/network.bin", "cannot read or write the network file"],
        run: |i| i.dry("nonet", "empty.toml"),
    },
    Case {
        id: "E19",
        code: exit_code::INPUT,
        needles: &[
            "notanetwork/network.bin",
            "not a valid pore network file",
            "missing magic",
        ],
        run: |i| i.dry("notanetwork", "empty.toml"),
    },
    Case {
        id: "E20",
        code: exit_code::INPUT,
        needles: &["version/network.bin", "format version 7"],
        run: |i| i.dry("version", "empty.toml"),
    },
    Case {
        id: "E21",
        code: exit_code::INPUT,
        needles: &[
            "truncated/network.bin",
            "undecodable payload (truncated or corrupted)",
        ],
        run: |i| i.dry("truncated", "empty.toml"),
    },
    Case {
        id: "E22",
        code: exit_code::INPUT,
        needles: &["trailing/network.bin", "3 trailing bytes"],
        run: |i| i.dry("trailing", "empty.toml"),
    },
    Case {
        id: "E23",
        code: exit_code::INPUT,
        needles: &[
            "inconsistent/network.bin",
            "inconsistent network",
            "main_sphere_count = 3, but the network stores 1 spheres",
        ],
        run: |i| i.dry("inconsistent", "empty.toml"),
    },
    Case {
        id: "E24",
        code: exit_code::INPUT,
        needles: &[
            "noambient/network.bin",
            "cannot dry this network",
            "holds no ambient pore",
        ],
        run: |i| i.dry("noambient", "empty.toml"),
    },
    Case {
        id: "E25",
        code: exit_code::CONFIG,
        needles: &["packing.particles", "must be >= 1"],
        run: |i| run(i.binary("dem-proc", &["generate", "particles.toml", "--out", "gen"])),
    },
    Case {
        id: "E26",
        code: exit_code::INPUT,
        needles: &["cannot read packing file", "nowhere.csv"],
        run: |i| {
            run(i.binary(
                "dem-proc",
                &[
                    "serve",
                    "--run-id",
                    "e26",
                    "--config",
                    "empty.toml",
                    "--packing",
                    "nowhere.csv",
                    "--work-dir",
                    "w26",
                ],
            ))
        },
    },
    Case {
        id: "E27",
        code: exit_code::USAGE,
        needles: &["invalid run id", "bad id!"],
        run: |i| {
            run(i.binary(
                "dem-proc",
                &[
                    "serve",
                    "--run-id",
                    "bad id!",
                    "--config",
                    "empty.toml",
                    "--packing",
                    "good.csv",
                    "--work-dir",
                    "w27",
                ],
            ))
        },
    },
    Case {
        id: "E28",
        code: exit_code::USAGE,
        needles: &["a value is required for '--packing"],
        run: |i| run(i.pnm(&["network", "--packing"])),
    },
    Case {
        id: "E29",
        code: exit_code::INPUT,
        needles: &["no summary", "nowhere/run.json"],
        run: |i| i.orchestrator(&["summary", "nowhere"]),
    },
    Case {
        id: "E30",
        code: exit_code::RESULTS_EXIST,
        needles: &["results directory taken already holds a run"],
        run: |i| i.orchestrator(&["run", "run.toml", "--out", "taken"]),
    },
    Case {
        id: "E31",
        code: exit_code::USAGE,
        needles: &["invalid run id", "bad id!"],
        run: |i| i.orchestrator(&["run", "run.toml", "--out", "o31", "--run-id", "bad id!"]),
    },
    Case {
        id: "E32",
        code: exit_code::CONFIG,
        needles: &["boundary_layer_packing", "nowhere.csv"],
        run: |i| i.orchestrator(&["run", "run-bl.toml", "--out", "o32"]),
    },
    Case {
        id: "E33",
        code: exit_code::INPUT,
        needles: &["cannot read packing file", "nowhere.csv"],
        run: |i| i.orchestrator(&["run", "run-nopacking.toml", "--out", "o33"]),
    },
    Case {
        id: "E34",
        code: exit_code::CONFIG,
        needles: &["cannot read config file", "nowhere.toml"],
        run: |i| i.orchestrator(&["run", "nowhere.toml", "--out", "o34"]),
    },
    Case {
        id: "E35",
        code: exit_code::CONFIG,
        needles: &["cannot start dem-proc (/nonexistent/dem)"],
        run: |_| {
            let fixture = Fixture::new(10);
            let config = fixture.config(&Setup::default());
            let text = std::fs::read_to_string(&config).expect("config");
            let text = text.replacen(
                &workspace_binary("test-dem").display().to_string(),
                "/nonexistent/dem",
                1,
            );
            std::fs::write(&config, text).expect("config");
            let f = integration_tests::run_orchestrator(
                &config,
                &fixture.out(),
                &unique_run_id("errors"),
            );
            Ended {
                code: f.code,
                stderr: f.stderr,
            }
        },
    },
    Case {
        id: "E36",
        code: exit_code::PROTOCOL,
        needles: &["protocol version mismatch: dem-proc speaks version 99"],
        run: |_| {
            coupled(Setup {
                dem_args: flags(&["--protocol-version", "99"]),
                ..Setup::default()
            })
        },
    },
    Case {
        id: "E37",
        code: exit_code::PROTOCOL,
        needles: &["particle count mismatch: pnm-proc has 11 particles, dem-proc has 10"],
        run: |_| {
            coupled(Setup {
                pnm_args: flags(&["--particle-offset", "1"]),
                ..Setup::default()
            })
        },
    },
    Case {
        id: "E38",
        code: exit_code::PROTOCOL,
        needles: &["forces of coupling step 4: payload has 29 values, handshake announced 30"],
        run: |_| {
            coupled(Setup {
                pnm_args: flags(&["--short-at-step", "4"]),
                ..Setup::default()
            })
        },
    },
    Case {
        id: "E39",
        code: exit_code::PROTOCOL,
        needles: &["forces of coupling step 1: particle 5 component 0 is NaN (not finite)"],
        run: |_| {
            coupled(Setup {
                pnm_args: flags(&["--nan-at-step", "1"]),
                ..Setup::default()
            })
        },
    },
    Case {
        id: "E40",
        code: exit_code::TIMEOUT,
        needles: &["timed out after 1s waiting for the dem-proc report of coupling step 3"],
        run: |_| {
            coupled(Setup {
                step_timeout_s: 1.0,
                dem_args: flags(&["--hang-at-step", "3"]),
                ..Setup::default()
            })
        },
    },
    Case {
        id: "E41",
        code: exit_code::PEER_FAILED,
        needles: &[
            "dem-proc (pid",
            "was killed by signal 9 (SIGKILL) during coupling step 2",
        ],
        run: |_| {
            coupled(Setup {
                dem_args: flags(&["--die-at-step", "2"]),
                ..Setup::default()
            })
        },
    },
    Case {
        id: "E42",
        code: exit_code::CONFIG,
        needles: &[
            "fraction.toml: cannot generate a packing",
            "36 coarse and 0 fine spheres",
        ],
        run: |i| run(i.binary("dem-proc", &["generate", "fraction.toml", "--out", "g42"])),
    },
    Case {
        id: "E43",
        code: exit_code::CONFIG,
        needles: &[
            "packing generation failed (exit status: 3)",
            "36 coarse and 0 fine spheres",
        ],
        run: |i| i.orchestrator(&["run", "fraction.toml", "--out", "o43"]),
    },
    Case {
        id: "E44",
        code: exit_code::INPUT,
        needles: &["no complete checkpoint in", "r44/checkpoints"],
        run: |i| {
            let out = i.resumable("r44");
            std::fs::remove_dir_all(out.join("checkpoints")).expect("rm");
            i.resume(&out, None)
        },
    },
    Case {
        id: "E45",
        code: exit_code::INPUT,
        needles: &["orchestrator.state refused: not a drysim checkpoint (no DRYSIMCK magic)"],
        run: |i| {
            let out = i.resumable("r45");
            edit_bytes(&out, "orchestrator.state", |b| *b = b"hello".to_vec());
            i.resume(&out, None)
        },
    },
    Case {
        id: "E46",
        code: exit_code::INPUT,
        needles: &["orchestrator.state refused: checkpoint format version 7, this program reads 2"],
        run: |i| {
            let out = i.resumable("r46");
            edit_bytes(&out, "orchestrator.state", |b| b[8] = 7);
            i.resume(&out, None)
        },
    },
    Case {
        id: "E47",
        code: exit_code::INPUT,
        needles: &["dem-proc.state refused: checkpoint truncated"],
        run: |i| {
            let out = i.resumable("r47");
            edit_bytes(&out, "dem-proc.state", |b| b.truncate(b.len() / 2));
            i.resume(&out, None)
        },
    },
    Case {
        id: "E48",
        code: exit_code::INPUT,
        needles: &["pnm-proc.state refused: checkpoint corrupted: digest"],
        run: |i| {
            let out = i.resumable("r48");
            edit_bytes(&out, "pnm-proc.state", |b| {
                let middle = b.len() / 2;
                b[middle] ^= 0x10;
            });
            i.resume(&out, None)
        },
    },
    Case {
        id: "E49",
        code: exit_code::INPUT,
        needles: &["orchestrator.state refused: checkpoint written by drysim 0.0.1 (protocol"],
        run: |i| {
            let out = i.resumable("r49");
            edit_header(&out, "orchestrator.state", |h| {
                h.program_version = "drysim 0.0.1".into();
            });
            i.resume(&out, None)
        },
    },
    Case {
        id: "E50",
        code: exit_code::INPUT,
        needles: &["orchestrator.state refused: checkpoint written by another build of drysim"],
        run: |i| {
            let out = i.resumable("r50");
            edit_header(&out, "orchestrator.state", |h| h.build_id ^= 1);
            i.resume(&out, None)
        },
    },
    Case {
        id: "E51",
        code: exit_code::CONFIG,
        needles: &["--resume: the configuration differs from the checkpoint's (config.toml digest"],
        run: |i| {
            let out = i.resumable("r51");
            let path = out.join("config.toml");
            let text = std::fs::read_to_string(&path).expect("config.toml");
            std::fs::write(&path, text + "\n# edited\n").expect("edit");
            i.resume(&out, None)
        },
    },
    Case {
        id: "E52",
        code: exit_code::CONFIG,
        needles: &["config given is not the one"],
        run: |i| {
            let out = i.resumable("r52");
            i.resume(&out, Some(&i.path("run.toml")))
        },
    },
    Case {
        id: "E53",
        code: exit_code::INPUT,
        needles: &[
            "--resume: packing",
            "has digest",
            "the checkpoint was taken with",
        ],
        run: |i| {
            let out = i.resumable("r53");
            let path = out.join("packing/packing.csv");
            let text = std::fs::read_to_string(&path).expect("packing.csv");
            // Spheres 0 and 1 swap places (ids stay in order): a valid packing, another digest.
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            let rest = |l: &str| l.split_once(',').map(|(_, r)| r.to_string()).expect("row");
            let (a, b) = (rest(&lines[1]), rest(&lines[2]));
            lines[1] = format!("0,{b}");
            lines[2] = format!("1,{a}");
            std::fs::write(&path, lines.join("\n") + "\n").expect("edit");
            i.resume(&out, None)
        },
    },
    Case {
        id: "E54",
        code: exit_code::NOT_IMPLEMENTED,
        needles: &["--resume: dem-proc does not support checkpoints"],
        run: |i| {
            let out = i.resumable("r54");
            // The same config, but its DEM program no longer announces the capability.
            let mut cmd = i.resume_command(&out, None);
            cmd.env(NO_CHECKPOINTS, "1");
            run(cmd)
        },
    },
];

/// The rows of docs/errors.md's catalogue: id, exit code, the whole row.
fn catalogue() -> Vec<(String, u8, String)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/errors.md");
    let text = std::fs::read_to_string(&path).expect("docs/errors.md");
    text.lines()
        .filter(|l| l.starts_with("| E"))
        .map(|row| {
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            // | id | process | refused | message | exit code |
            let code = cells[cells.len() - 2]
                .split_whitespace()
                .next()
                .and_then(|c| c.parse().ok())
                .unwrap_or_else(|| panic!("no exit code in {row}"));
            (cells[1].to_string(), code, row.to_string())
        })
        .collect()
}

#[test]
fn every_catalogued_error_has_its_code_and_names_the_problem() {
    let docs = catalogue();
    let ids: Vec<&str> = CASES.iter().map(|c| c.id).collect();
    let documented: Vec<&str> = docs.iter().map(|(id, _, _)| id.as_str()).collect();
    assert_eq!(
        documented, ids,
        "docs/errors.md and this table list the same entries"
    );
    assert!(CASES.len() >= 30);
    let inputs = Inputs::new();
    let mut failures = Vec::new();
    // Three at a time: each is a process or a small coupled run.
    for chunk in CASES.chunks(3) {
        let ended: Vec<(&Case, Ended)> = std::thread::scope(|s| {
            let handles: Vec<_> = chunk
                .iter()
                .map(|case| (case, s.spawn(|| (case.run)(&inputs))))
                .collect();
            handles
                .into_iter()
                .map(|(case, h)| (case, h.join().expect("case thread")))
                .collect()
        });
        for (case, ended) in ended {
            let (_, doc_code, row) = docs
                .iter()
                .find(|(id, _, _)| id == case.id)
                .expect("documented");
            if *doc_code != case.code {
                failures.push(format!(
                    "{}: docs/errors.md says exit code {doc_code}, the test {}",
                    case.id, case.code
                ));
            }
            if ended.code != Some(i32::from(case.code)) {
                failures.push(format!(
                    "{}: exit code {:?}, expected {}:\n{}",
                    case.id, ended.code, case.code, ended.stderr
                ));
            }
            for needle in case.needles {
                if !ended.stderr.contains(needle) {
                    failures.push(format!(
                        "{}: {needle:?} not in the message:\n{}",
                        case.id, ended.stderr
                    ));
                }
                if !row.contains(needle) {
                    failures.push(format!(
                        "{}: {needle:?} not in its row of docs/errors.md",
                        case.id
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}
