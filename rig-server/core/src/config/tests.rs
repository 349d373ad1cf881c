//! The settings: parsing, the merge, the checks and their messages.

use super::*;

#[test]
fn the_documented_example_parses_and_checks() {
    let text = include_str!("../../../../docs/examples/trial.toml");
    let spec = TrialConfig::from_toml(text).unwrap().check().unwrap();
    assert_eq!(spec.rate_hz, 2000.0);
    assert_eq!(spec.controller, ControllerKind::Clf);
    assert_eq!(spec.link_faults.corrupt_pct, 0.5);
    assert_eq!(spec.periods(), 7000, "paper-exp1 lasts 3.5 s");
}

#[test]
fn params_are_for_the_boards_own_controller_and_each_bad_one_is_named() {
    let cfg = |controller: &str, params: &[(&str, f64)]| TrialConfig {
        controller: Some(controller.into()),
        params: params.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
        ..TrialConfig::default()
    };
    let errs = cfg("clf", &[("omega_n", 1.0)]).check().unwrap_err().0;
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].field, "params");
    assert!(
        errs[0].message.contains("controller = \"board\""),
        "{errs:?}"
    );

    let bad = [("", 1.0), ("a b", 1.0), ("k", f64::NAN), ("big", 1e300)];
    let errs = cfg("board", &bad).check().unwrap_err().0;
    let fields: Vec<&str> = errs.iter().map(|e| e.field.as_str()).collect();
    assert_eq!(fields, ["params.", "params.a b", "params.big", "params.k"]);

    let spec = cfg("board", &[("omega_n", 15.0)]).check().unwrap();
    assert_eq!(spec.params.get("omega_n"), Some(&15.0));
    // Flags over a file: per name.
    let file = cfg("board", &[("omega_n", 15.0), ("zeta", 0.7)]);
    let flags = TrialConfig {
        params: [("zeta".to_string(), 0.9)].into(),
        ..TrialConfig::default()
    };
    let merged = flags.over(file).check().unwrap();
    assert_eq!(
        merged.params.into_iter().collect::<Vec<_>>(),
        [("omega_n".to_string(), 15.0), ("zeta".to_string(), 0.9)]
    );
}

#[test]
fn every_bad_field_is_named_at_once() {
    let cfg = TrialConfig {
        rate_hz: Some(100.0),
        controller: Some("lqr".into()),
        scenario: Some("paper-exp9".into()),
        clf: ClfConfig {
            gamma: Some([30.0, -1.0, 50.0]),
            ..ClfConfig::default()
        },
        link_faults: LinkFaultsConfig {
            drop_pct: Some(150.0),
            ..LinkFaultsConfig::default()
        },
        ..TrialConfig::default()
    };
    let errs = cfg.check().unwrap_err().0;
    let fields: Vec<&str> = errs.iter().map(|e| e.field.as_str()).collect();
    for f in [
        "rate_hz",
        "controller",
        "scenario",
        "clf.gamma",
        "link_faults.drop_pct",
    ] {
        assert!(fields.contains(&f), "{f} missing from {fields:?}");
    }
    let scenario = errs.iter().find(|e| e.field == "scenario").unwrap();
    assert!(
        scenario.message.contains("paper-exp2"),
        "an unknown preset lists the presets: {}",
        scenario.message
    );
    let controller = errs.iter().find(|e| e.field == "controller").unwrap();
    assert!(
        controller.message.contains("clf-no-attenuation"),
        "{}",
        controller.message
    );
}

#[test]
fn unknown_fields_are_refused_by_name() {
    let e = TrialConfig::from_toml("rate_hz = 1000\nrate = 5\n").unwrap_err();
    assert!(e.contains("rate"), "{e}");
}

#[test]
fn boards_parse_with_clear_errors() {
    assert_eq!(
        BoardSpec::parse("serial:/dev/ttyACM0@115200").unwrap(),
        BoardSpec::Serial {
            path: "/dev/ttyACM0".into(),
            baud: 115_200
        }
    );
    assert_eq!(
        BoardSpec::parse("serial:/dev/ttyACM0").unwrap(),
        BoardSpec::Serial {
            path: "/dev/ttyACM0".into(),
            baud: 921_600
        }
    );
    assert!(
        BoardSpec::parse("tcp:localhost")
            .unwrap_err()
            .contains("tcp:HOST:PORT")
    );
    assert!(BoardSpec::parse("usb").unwrap_err().contains("allowed"));
    assert_eq!(
        BoardSpec::parse("qemu").unwrap().default_timing(),
        Timing::Lockstep
    );
    assert_eq!(
        BoardSpec::parse("tcp:h:1").unwrap().default_timing(),
        Timing::RealTime
    );
}

#[test]
fn exec_boards_parse_shell_words_and_print_back_to_the_same_board() {
    let b = BoardSpec::parse("exec:./board --gain '1.5 2' \"a b\"").unwrap();
    assert_eq!(
        b,
        BoardSpec::Exec {
            program: "./board".into(),
            args: vec!["--gain".into(), "1.5 2".into(), "a b".into()],
        }
    );
    assert_eq!(BoardSpec::parse(&b.to_string()).unwrap(), b, "{b}");
    assert_eq!(b.default_timing(), Timing::Lockstep);
    for (bad, says) in [
        ("exec:", "names no program"),
        ("exec:   ", "names no program"),
        ("exec:./b 'open", "unbalanced quotes"),
        ("qemu:", "names no image"),
    ] {
        let e = BoardSpec::parse(bad).unwrap_err();
        assert!(e.contains(says), "{bad}: {e}");
    }
    let q = BoardSpec::parse("qemu:/srv/fw.elf").unwrap();
    assert_eq!(
        q,
        BoardSpec::QemuElf {
            elf: "/srv/fw.elf".into()
        }
    );
    assert_eq!(q.to_string(), "qemu:/srv/fw.elf");
}

#[test]
fn a_betaflight_board_flies_its_own_controller_in_real_time_with_its_cli_lines() {
    let cfg = |extra: &str| {
        TrialConfig::from_toml(&format!("board = \"betaflight:/opt/bf.elf\"\n{extra}")).unwrap()
    };
    let spec = cfg("betaflight_cli = [\"set p_roll = 60\"]")
        .check()
        .unwrap();
    assert_eq!(spec.controller, ControllerKind::Board);
    assert_eq!(spec.timing, Timing::RealTime);
    assert_eq!(
        spec.board,
        BoardSpec::Betaflight {
            elf: "/opt/bf.elf".into(),
            cli: vec!["set p_roll = 60".into()],
            frame: plant_model::Frame::Plus,
        }
    );
    assert_eq!(spec.board.to_string(), "betaflight:/opt/bf.elf");
    for (extra, field, says) in [
        ("timing = \"lockstep\"", "timing", "realtime only"),
        (
            "controller = \"clf\"",
            "controller",
            "Betaflight's own controller",
        ),
        ("actuators = \"ideal\"", "actuators", "realistic only"),
        (
            "betaflight_cli = [\"save\"]",
            "betaflight_cli[0]",
            "the rig's to give",
        ),
        ("betaflight_cli = [\"\"]", "betaflight_cli[0]", "empty"),
        (
            "betaflight_cli = [\"set a = 1\\nsave\"]",
            "betaflight_cli[0]",
            "line breaks",
        ),
    ] {
        let e = cfg(extra).check().unwrap_err();
        let hit = e.0.iter().find(|f| f.field == field);
        assert!(
            hit.is_some_and(|f| f.message.contains(says)),
            "{extra}: {e:?}"
        );
    }
    let other = TrialConfig::from_toml("betaflight_cli = [\"set p_roll = 60\"]").unwrap();
    let e = other.check().unwrap_err();
    assert!(e.0.iter().any(|f| f.field == "betaflight_cli"), "{e:?}");
    assert!(
        BoardSpec::parse("betaflight:")
            .unwrap_err()
            .contains("names no SITL")
    );
}

#[test]
fn pinning_is_for_lockstep_on_a_cpu_that_exists_and_not_for_qemu() {
    let cfg = |board: &str, timing: &str, cpu: usize| TrialConfig {
        board: Some(board.into()),
        timing: Some(timing.parse().unwrap()),
        pin_cpu: Some(cpu),
        ..TrialConfig::default()
    };
    let message = |c: TrialConfig| {
        let errs = c.check().unwrap_err().0;
        assert_eq!(errs.len(), 1, "{errs:?}");
        assert_eq!(errs[0].field, "pin_cpu");
        errs[0].message.clone()
    };
    assert_eq!(
        cfg("virtual", "lockstep", 0).check().unwrap().pin_cpu,
        Some(0)
    );
    assert!(message(cfg("virtual", "realtime", 0)).contains("lockstep"));
    assert!(message(cfg("qemu", "lockstep", 0)).contains("QEMU"));
    let cpus = std::thread::available_parallelism().unwrap().get();
    let m = message(cfg("virtual", "lockstep", cpus));
    assert!(m.contains(&format!("0–{}", cpus - 1)), "{m}");
}

#[test]
fn idle_polling_defaults_to_lockstep_trials_with_a_board_outside_the_process() {
    let poll = |board: &str, timing: Option<&str>, set: Option<bool>| {
        TrialConfig {
            board: Some(board.into()),
            timing: timing.map(|t| t.parse().unwrap()),
            poll_idle: set,
            ..TrialConfig::default()
        }
        .check()
        .unwrap()
        .poll_idle
    };
    assert!(poll("virtual", None, None));
    assert!(poll("qemu", None, None));
    assert!(!poll("in-process", None, None), "no wake-ups to speed up");
    assert!(!poll("virtual", Some("realtime"), None));
    assert!(
        !poll("serial:/dev/ttyACM0", None, None),
        "real time by default"
    );
    assert!(
        poll("virtual", Some("realtime"), Some(true)),
        "the user's call"
    );
    assert!(!poll("virtual", None, Some(false)));
}

#[test]
fn flags_override_the_file() {
    let file = TrialConfig {
        rate_hz: Some(2000.0),
        seed: Some(3),
        ..TrialConfig::default()
    };
    let flags = TrialConfig {
        seed: Some(9),
        ..TrialConfig::default()
    };
    let merged = flags.over(file);
    assert_eq!((merged.rate_hz, merged.seed), (Some(2000.0), Some(9)));
}

/// The flags of `rig-server trial` are the clap form of the same struct.
#[derive(clap::Parser)]
struct Cli {
    #[command(flatten)]
    trial: TrialConfig,
}

fn flags(args: &[&str]) -> TrialConfig {
    use clap::Parser;
    Cli::try_parse_from(std::iter::once("trial").chain(args.iter().copied()))
        .unwrap()
        .trial
}

#[test]
fn the_flags_and_the_toml_file_are_one_definition() {
    let from_flags = flags(&[
        "--board",
        "in-process",
        "--controller",
        "clf-no-attenuation",
        "--rate-hz",
        "500",
        "--timing",
        "lockstep",
        "--clf-delta",
        "0.2",
        "--clf-rho",
        "grouped",
        "--drop-pct",
        "5",
        "--betaflight-cli",
        "set p_roll = 60",
    ]);
    let from_toml = TrialConfig::from_toml(
        r#"
        board = "in-process"
        controller = "clf-no-attenuation"
        rate_hz = 500.0
        timing = "lockstep"
        betaflight_cli = ["set p_roll = 60"]
        clf = { delta = 0.2, rho = "grouped" }
        link_faults = { drop_pct = 5.0 }
        "#,
    )
    .unwrap();
    assert_eq!(from_flags, from_toml);
    // And the API's JSON body is the serde form of the same struct.
    let json = serde_json::to_string(&from_toml).unwrap();
    assert_eq!(
        serde_json::from_str::<TrialConfig>(&json).unwrap(),
        from_flags
    );
}

#[test]
fn a_flag_overrides_a_file_field_by_field_link_faults_too() {
    let file = TrialConfig::from_toml(
        "link_faults = { drop_pct = 5.0, delay_us = 300.0 }\nclf = { alpha = 2.0, delta = 0.1 }",
    )
    .unwrap();
    // An explicit 0 is a value, not "unset": it turns the file's delay off.
    let merged = flags(&["--delay-us", "0", "--clf-delta", "0.3"]).over(file);
    assert_eq!(merged.link_faults.drop_pct, Some(5.0));
    assert_eq!(merged.link_faults.delay_us, Some(0.0));
    assert_eq!(merged.clf.alpha, Some(2.0));
    assert_eq!(merged.clf.delta, Some(0.3));
    let spec = merged.check().unwrap();
    assert_eq!(spec.link_faults.drop_pct, 5.0);
    assert_eq!(spec.link_faults.delay_us, 0.0);
}

#[test]
fn a_bad_flag_value_is_refused_with_the_allowed_ones() {
    use clap::Parser;
    let err = Cli::try_parse_from(["trial", "--sensors", "perfect"])
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("ideal") && err.contains("realistic"), "{err}");
    let err = Cli::try_parse_from(["trial", "--controller", "lqr"])
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("clf-no-attenuation"), "{err}");
}
#[test]
fn an_ardupilot_board_flies_its_own_controller_in_lockstep_with_its_parameters() {
    let cfg = |extra: &str| {
        TrialConfig::from_toml(&format!("board = \"ardupilot:/opt/arducopter\"\n{extra}")).unwrap()
    };
    let spec = cfg("ardupilot_params = [\"ATC_RAT_RLL_P=0.15\"]\n[vehicle]\nframe = \"x\"")
        .check()
        .unwrap();
    assert_eq!(spec.controller, ControllerKind::Board);
    assert_eq!(spec.timing, Timing::Lockstep);
    assert_eq!(
        spec.board,
        BoardSpec::Ardupilot {
            bin: "/opt/arducopter".into(),
            params: vec![("ATC_RAT_RLL_P".into(), "0.15".into())],
            frame: plant_model::Frame::X,
        }
    );
    // `params`, as a px4 board takes them, after the older `ardupilot_params` lines.
    let both = cfg("ardupilot_params = [\"ATC_RAT_RLL_P=0.15\"]\nparams = { ATC_ANG_RLL_P = 6.0 }")
        .check()
        .unwrap();
    let BoardSpec::Ardupilot { params, .. } = &both.board else {
        panic!("{:?}", both.board)
    };
    assert_eq!(
        params,
        &[
            ("ATC_RAT_RLL_P".to_string(), "0.15".to_string()),
            ("ATC_ANG_RLL_P".to_string(), "6".to_string())
        ]
    );
    assert!(
        both.params.is_empty(),
        "not the hilrig board's own parameters"
    );
    assert_eq!(spec.board.to_string(), "ardupilot:/opt/arducopter");
    assert_eq!(
        cfg("timing = \"realtime\"").check().unwrap().timing,
        Timing::RealTime
    );
    for (extra, field, says) in [
        (
            "controller = \"pid\"",
            "controller",
            "ArduPilot's own controller",
        ),
        ("actuators = \"ideal\"", "actuators", "realistic only"),
        (
            "ardupilot_params = [\"atc=1\"]",
            "ardupilot_params[0]",
            "upper-case",
        ),
        (
            "ardupilot_params = [\"ATC_RAT_RLL_P\"]",
            "ardupilot_params[0]",
            "NAME=VALUE",
        ),
        (
            "ardupilot_params = [\"X=inf\"]",
            "ardupilot_params[0]",
            "finite",
        ),
        (
            "params = { atc_rat = 1.0 }",
            "params.atc_rat",
            "an ArduPilot parameter name",
        ),
        (
            "params = { ATC_RAT_RLL_P = nan }",
            "params.ATC_RAT_RLL_P",
            "finite",
        ),
        (
            "ardupilot_params = [\"ATC_RAT_RLL_P=0.1\"]\nparams = { ATC_RAT_RLL_P = 0.2 }",
            "params.ATC_RAT_RLL_P",
            "ardupilot_params[0]",
        ),
    ] {
        let e = cfg(extra).check().unwrap_err();
        let hit = e.0.iter().find(|f| f.field == field);
        assert!(
            hit.is_some_and(|f| f.message.contains(says)),
            "{extra}: {e:?}"
        );
    }
    let other = TrialConfig::from_toml("ardupilot_params = [\"A=1\"]").unwrap();
    let e = other.check().unwrap_err();
    assert!(e.0.iter().any(|f| f.field == "ardupilot_params"), "{e:?}");
    assert!(
        BoardSpec::parse("ardupilot:")
            .unwrap_err()
            .contains("names no SITL")
    );
}

#[test]
fn an_x_frame_is_flown_by_a_betaflight_board_and_refused_by_name_on_any_other() {
    let spec =
        TrialConfig::from_toml("board = \"betaflight:/opt/bf.elf\"\n[vehicle]\nframe = \"x\"\n")
            .unwrap()
            .check()
            .unwrap();
    assert!(matches!(
        spec.board,
        BoardSpec::Betaflight {
            frame: plant_model::Frame::X,
            ..
        }
    ));
    assert_eq!(
        spec.vehicle.as_ref().map(|v| v.params.frame),
        Some(plant_model::Frame::X)
    );
    for board in ["in-process", "virtual", "qemu"] {
        let errs =
            TrialConfig::from_toml(&format!("board = \"{board}\"\n[vehicle]\nframe = \"x\"\n"))
                .unwrap()
                .check()
                .unwrap_err()
                .0;
        assert_eq!(errs.len(), 1, "{errs:?}");
        assert_eq!(errs[0].field, "vehicle.frame");
        assert!(
            errs[0]
                .message
                .contains("betaflight, px4 and ardupilot boards only"),
            "{errs:?}"
        );
    }
    // '+' is the default, said or not, and a frame that is neither is refused by the parser.
    let plus = TrialConfig::from_toml("[vehicle]\nframe = \"plus\"\n")
        .unwrap()
        .check()
        .unwrap();
    assert_eq!(
        plus.vehicle.map(|v| v.params.frame),
        Some(plant_model::Frame::Plus)
    );
    let e = TrialConfig::from_toml("[vehicle]\nframe = \"h\"\n").unwrap_err();
    assert!(
        e.to_string().contains("plus") && e.to_string().contains("x"),
        "{e}"
    );
}

#[test]
fn a_px4_board_flies_its_own_controller_at_250_hz_in_lockstep_with_px4_parameters() {
    let cfg = |extra: &str| {
        TrialConfig::from_toml(&format!("board = \"px4:/opt/px4/bin/px4\"\n{extra}")).unwrap()
    };
    let spec = cfg("params = { MC_ROLL_P = 6.5, SYS_HITL = 0 }")
        .check()
        .unwrap();
    assert_eq!(spec.controller, ControllerKind::Board);
    assert_eq!(spec.timing, Timing::Lockstep);
    assert_eq!(spec.rate_hz, 250.0);
    assert!(
        spec.params.is_empty(),
        "PX4's, not the rig's: {:?}",
        spec.params
    );
    assert_eq!(
        spec.board,
        BoardSpec::Px4 {
            bin: "/opt/px4/bin/px4".into(),
            params: vec![
                ("MC_ROLL_P".into(), "6.5".into()),
                ("SYS_HITL".into(), "0".into())
            ],
            frame: plant_model::Frame::Plus,
        }
    );
    assert_eq!(spec.board.to_string(), "px4:/opt/px4/bin/px4");
    assert_eq!(
        BoardSpec::parse("px4:/opt/px4/bin/px4")
            .unwrap()
            .to_string(),
        "px4:/opt/px4/bin/px4"
    );
    assert!(
        BoardSpec::parse("px4:")
            .unwrap_err()
            .contains("px4:PX4_BIN")
    );
    assert_eq!(
        cfg("timing = \"realtime\"").check().unwrap().timing,
        Timing::RealTime
    );
    let x = cfg("[vehicle]\nframe = \"x\"").check().unwrap();
    assert!(matches!(
        x.board,
        BoardSpec::Px4 {
            frame: plant_model::Frame::X,
            ..
        }
    ));
    for (extra, field, says) in [
        ("rate_hz = 1000", "rate_hz", "PX4's sensor rate, 250 Hz"),
        ("controller = \"clf\"", "controller", "PX4's own controller"),
        ("actuators = \"ideal\"", "actuators", "realistic only"),
        (
            "params = { mc_roll_p = 1 }",
            "params.mc_roll_p",
            "PX4 parameter name",
        ),
    ] {
        let errs = cfg(extra).check().unwrap_err().0;
        assert_eq!(errs.len(), 1, "{extra}: {errs:?}");
        assert_eq!(errs[0].field, field, "{extra}");
        assert!(errs[0].message.contains(says), "{extra}: {errs:?}");
    }
}

#[test]
fn a_mavlink_board_is_px4_in_hitl_on_a_serial_or_tcp_link_in_real_time() {
    let cfg = |board: &str, extra: &str| {
        TrialConfig::from_toml(&format!("board = \"{board}\"\n{extra}")).unwrap()
    };
    let spec = cfg(
        "mavlink:serial:/dev/ttyACM0@921600",
        "params = { MC_ROLL_P = 6.5 }",
    )
    .check()
    .unwrap();
    assert_eq!(spec.timing, Timing::RealTime);
    assert_eq!(spec.rate_hz, 250.0);
    assert_eq!(spec.controller, ControllerKind::Board);
    assert_eq!(
        spec.board,
        BoardSpec::Mavlink {
            address: "serial:/dev/ttyACM0@921600".into(),
            params: vec![("MC_ROLL_P".into(), "6.5".into())],
            frame: plant_model::Frame::Plus,
        }
    );
    assert_eq!(spec.board.to_string(), "mavlink:serial:/dev/ttyACM0@921600");
    let tcp = cfg("mavlink:tcp:10.0.0.2:5760", "rate_hz = 1000")
        .check()
        .unwrap();
    assert_eq!(tcp.board.to_string(), "mavlink:tcp:10.0.0.2:5760");
    assert_eq!(tcp.rate_hz, 1000.0);
    assert!(
        BoardSpec::parse("mavlink:qemu")
            .unwrap_err()
            .contains("mavlink:tcp:HOST:PORT")
    );
    for (extra, field, says) in [
        ("timing = \"lockstep\"", "timing", "realtime only"),
        ("actuators = \"ideal\"", "actuators", "realistic only"),
        ("controller = \"pid\"", "controller", "PX4's own controller"),
    ] {
        let errs = cfg("mavlink:tcp:h:1", extra).check().unwrap_err().0;
        assert_eq!(errs.len(), 1, "{extra}: {errs:?}");
        assert_eq!(errs[0].field, field, "{extra}");
        assert!(errs[0].message.contains(says), "{extra}: {errs:?}");
    }
}
