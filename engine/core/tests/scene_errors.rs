//! A table of broken scene files and the messages they must produce.

mod common;

struct Case {
    name: &'static str,
    text: &'static str,
    /// (line, column, field, fragments the message must contain)
    expect: &'static [(usize, usize, &'static str, &'static [&'static str])],
}

const CASES: &[Case] = &[
    Case {
        name: "unknown top-level key with suggestion",
        text: "name = \"t\"\nefects = [\"alpha\"]\n",
        expect: &[(
            2,
            1,
            "efects",
            &["unknown key `efects`", "did you mean `effects`"],
        )],
    },
    Case {
        name: "unknown effect",
        text: "effects = [\"alpha\", \"sonud\"]\n",
        expect: &[(
            1,
            21,
            "effects[1]",
            &["unknown effect \"sonud\"", "alpha, beta"],
        )],
    },
    Case {
        name: "missing prerequisite",
        text: "effects = [\"beta\"]\n",
        expect: &[(1, 12, "effects", &["needs effect \"alpha\""])],
    },
    Case {
        name: "wrong type",
        text: "effects = [\"alpha\"]\n[alpha]\ngain = \"loud\"\n",
        expect: &[(
            3,
            8,
            "alpha.gain",
            &["expected a number in [0, 10]", "found a string", "\"loud\""],
        )],
    },
    Case {
        name: "out of range",
        text: "effects = [\"alpha\"]\n[alpha]\ngain = 11.5\n",
        expect: &[(
            3,
            8,
            "alpha.gain",
            &["value 11.5 is out of range", "[0, 10]"],
        )],
    },
    Case {
        name: "unknown key in effect section",
        text: "effects = [\"alpha\"]\n[alpha]\ngian = 2\n",
        expect: &[(
            3,
            1,
            "alpha.gian",
            &[
                "unknown key `gian` in [alpha]",
                "allowed keys: gain",
                "did you mean `gain`",
            ],
        )],
    },
    Case {
        name: "bad choice",
        text: "effects = [\"alpha\", \"beta\"]\n[beta]\nmode = \"medium\"\n",
        expect: &[(
            3,
            8,
            "beta.mode",
            &["unknown value \"medium\"", "\"soft\", \"hard\""],
        )],
    },
    Case {
        name: "tank inverted and vector too short",
        text: "[tank]\nmin = [0, 0]\nmax = [-1, 1, 1]\n",
        expect: &[
            (
                2,
                7,
                "tank.min",
                &["array of 3 numbers", "found 2 elements"],
            ),
            (3, 7, "tank.max", &["must be greater than min"]),
        ],
    },
    Case {
        name: "non-finite number",
        text: "[clock]\nfixed_dt = nan\n",
        expect: &[(2, 12, "clock.fixed_dt", &["out of range", "(0, 1]"])],
    },
    Case {
        name: "syntax error",
        text: "name = \"t\"\neffects = [\"alpha\"\n",
        expect: &[(2, 0, "", &["TOML syntax error"])],
    },
    Case {
        name: "duplicate effect",
        text: "effects = [\"alpha\", \"alpha\"]\n",
        expect: &[(1, 21, "effects[1]", &["listed twice"])],
    },
    Case {
        name: "every error is reported, in file order",
        text: "nmae = 1\neffects = [\"alpha\", 3]\n[alpha]\ngain = -1\n[output]\nwidth = 2\n",
        expect: &[
            (1, 1, "nmae", &["unknown key", "did you mean `name`"]),
            (
                2,
                21,
                "effects[1]",
                &["expected a string, found an integer"],
            ),
            (4, 8, "alpha.gain", &["out of range"]),
            (
                6,
                9,
                "output.width",
                &["value 2 is out of range", "[16, 8192]"],
            ),
        ],
    },
];

#[test]
fn broken_scenes_produce_their_messages() {
    for case in CASES {
        let errors = common::plan(case.text).expect_err(case.name).0;
        assert_eq!(
            errors.len(),
            case.expect.len(),
            "{}: got {:#?}",
            case.name,
            errors
        );
        for (e, (line, col, field, frags)) in errors.iter().zip(case.expect.iter()) {
            assert_eq!(e.file.to_str(), Some("test.toml"), "{}", case.name);
            assert_eq!(e.line, *line, "{}: line of {e}", case.name);
            if *col > 0 {
                assert_eq!(e.column, *col, "{}: column of {e}", case.name);
            }
            assert_eq!(e.field, *field, "{}: field of {e}", case.name);
            let shown = e.to_string();
            assert!(
                shown.starts_with(&format!("test.toml:{line}:")),
                "{}: {shown}",
                case.name
            );
            for f in *frags {
                assert!(shown.contains(f), "{}: `{shown}` lacks `{f}`", case.name);
            }
        }
    }
}

#[test]
fn a_valid_scene_has_no_errors_and_reads_the_common_part() {
    let plan = common::plan(
        "name = \"Dark tank\"\neffects = [\"alpha\"]\n[tank]\nmin = [0, 0, 0]\nmax = [1, 2, 3]\n\
         [clock]\nfixed_dt = 0.01\n[output]\nwidth = 320\nheight = 200\n[alpha]\ngain = 2\n",
    )
    .expect("valid");
    assert_eq!(plan.common.info.name, "Dark tank");
    assert_eq!(plan.common.tank.max.z, 3.0);
    assert_eq!(plan.common.clock.fixed_dt, 0.01);
    assert_eq!(
        (plan.common.output.width, plan.common.output.height),
        (320, 200)
    );
    assert_eq!(plan.effects().collect::<Vec<_>>(), ["alpha"]);
}

#[test]
fn an_unreadable_file_is_an_error_not_a_panic() {
    let errors = noctiluca_engine::scene::ScenePlan::load(
        std::path::Path::new("/nonexistent/scene.toml"),
        &common::registry(),
    )
    .expect_err("missing file");
    assert!(
        errors
            .to_string()
            .contains("/nonexistent/scene.toml: cannot read the scene file")
    );
}
