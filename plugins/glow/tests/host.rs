//! The pattern host with the real embedded interpreter: hot reload, transitions, and every
//! fault case (each keeps the last good pattern running).
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use noctiluca_python::api::FrameArrays;
use noctiluca_python::{HookOutcome, HostConfig, HostEvent, PatternHost};

struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Self {
        Dir(tempfile::tempdir().expect("temp dir"))
    }
    fn write(&self, name: &str, body: &str) -> PathBuf {
        let p = self.0.path().join(name);
        std::fs::write(
            &p,
            format!("import noctiluca as nl\nimport numpy as np\n{body}\n"),
        )
        .expect("write pattern");
        p
    }
}

/// A generous hook budget: tests share two cores with the rest of the suite, and only the
/// overrun tests need the budget to be reached.
fn config() -> HostConfig {
    HostConfig {
        hook_budget: Duration::from_millis(500),
        load_budget: Duration::from_secs(2),
        reload_interval: Duration::from_millis(100),
    }
}

/// The tests of this file, one at a time. They share the process's one interpreter and its
/// lock: an endless loop of one test holds that lock for seconds, in 5 ms turns with every
/// other thread that waits for it, and the interrupt another test times has to pass it
/// (a hook interrupted within its 500 ms budget once missed the 300 ms it is given to
/// report its line, while the endless load ran beside it). An installation runs one host.
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static ONE: Mutex<()> = Mutex::new(());
    // A test that failed while holding it leaves it poisoned; the next may still run.
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

fn start(path: &Path) -> PatternHost {
    let (host, events) = PatternHost::start(path, config());
    assert!(
        matches!(events.as_slice(), [HostEvent::Activated(_)]),
        "{events:?}"
    );
    host
}

/// Calls `update` until an event arrives or `limit` passes; the events and the wait.
fn wait_event(host: &mut PatternHost, limit: Duration) -> (Vec<HostEvent>, Duration) {
    let t0 = Instant::now();
    loop {
        let ev = host.update(0.0);
        if !ev.is_empty() || t0.elapsed() > limit {
            return (ev, t0.elapsed());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn arrays(n: usize) -> FrameArrays {
    let mut a = FrameArrays::default();
    a.resize(n);
    for (i, l) in a.light.iter_mut().enumerate() {
        *l = i as f32 / n as f32;
    }
    a.color.fill(0.25);
    a
}

fn fault_message(ev: &[HostEvent]) -> String {
    match ev {
        [HostEvent::Fault { error, .. }] => error.to_string(),
        other => panic!("expected one fault, got {other:?}"),
    }
}

#[test]
fn parameters_load_and_an_edit_applies_within_a_second() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write(
        "p.py",
        "pattern = nl.Pattern('one', decay=0.5, threshold=0.2)",
    );
    let mut host = start(&p);
    assert_eq!(host.params().decay, 0.5);
    assert_eq!(host.active().unwrap().name, "one");
    assert!(!host.wants_frame(), "no hooks, no frames for Python");
    d.write("p.py", "pattern = nl.Pattern('two', decay=0.7)");
    let (ev, waited) = wait_event(&mut host, Duration::from_secs(3));
    assert!(
        matches!(ev.as_slice(), [HostEvent::Activated(s)] if s.name == "two"),
        "{ev:?}"
    );
    assert!(waited < Duration::from_secs(1), "reload took {waited:?}");
    assert_eq!(host.params().decay, 0.7);
    assert_eq!(
        host.params().threshold,
        0.1,
        "a reload starts from the defaults"
    );
}

#[test]
fn a_syntax_error_keeps_the_last_good_pattern_and_names_the_line() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write("p.py", "pattern = nl.Pattern('good', decay=0.5)");
    let mut host = start(&p);
    d.write("p.py", "pattern = nl.Pattern('bad',\n  decay=0.5\nx = = 1");
    let (ev, _) = wait_event(&mut host, Duration::from_secs(3));
    let msg = fault_message(&ev);
    // Line 3 of the file (the test's two import lines come first): the open parenthesis.
    assert!(
        msg.contains("SyntaxError") && msg.contains("p.py:3:"),
        "{msg}"
    );
    assert_eq!(host.active().unwrap().name, "good");
    assert_eq!(host.params().decay, 0.5);
    // Fixed: picked up again.
    d.write("p.py", "pattern = nl.Pattern('fixed')");
    let (ev, _) = wait_event(&mut host, Duration::from_secs(3));
    assert!(matches!(ev.as_slice(), [HostEvent::Activated(s)] if s.name == "fixed"));
}

#[test]
fn an_exception_or_a_wrong_type_at_load_keeps_the_last_good_pattern() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write("p.py", "pattern = nl.Pattern('good')");
    let mut host = start(&p);
    let cases = [
        (
            "raise RuntimeError('boom')\npattern = nl.Pattern()",
            "RuntimeError: boom",
        ),
        (
            "pattern = nl.Pattern(threshold='high')",
            "Pattern.threshold: expected a number",
        ),
        ("pattern = nl.Pattern(decay=-1)", "decay = -1"),
        (
            "pattern = nl.Pattern(glitter=1)",
            "no parameter \"glitter\"",
        ),
        ("pattern = 42", "expected a noctiluca.Pattern"),
        ("x = 1", "defines no `pattern`"),
        (
            "pattern = nl.Pattern(colour=nl.Ramp([(2.0, '#ffffff')]))",
            "outside [0, 1]",
        ),
    ];
    for (body, want) in cases {
        d.write("p.py", body);
        let (ev, _) = wait_event(&mut host, Duration::from_secs(3));
        let msg = fault_message(&ev);
        assert!(msg.contains(want), "{body}: {msg}");
        assert!(msg.contains("p.py"), "{msg}");
        assert_eq!(host.active().unwrap().name, "good", "{body}");
    }
}

#[test]
fn a_hook_writes_colours_by_particle() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write(
        "p.py",
        "pattern = nl.Pattern('hook')\n\
         @pattern.on_frame\n\
         def f(frame):\n    frame.color[:, 0] = frame.light\n    frame.color[:, 1] = frame.time",
    );
    let mut host = start(&p);
    assert!(host.wants_frame());
    let mut a = arrays(100);
    let out = host.run_frame(2.5, 1.0 / 60.0, &mut a, &[]);
    assert_eq!(out, HookOutcome::Ran);
    assert_eq!(a.color.len(), 300);
    for i in 0..100 {
        assert_eq!(a.color[3 * i], i as f32 / 100.0);
        assert_eq!(a.color[3 * i + 1], 2.5);
        assert_eq!(a.color[3 * i + 2], 0.25, "untouched channel kept");
    }
}

#[test]
fn a_hook_that_raises_or_writes_the_wrong_shape_falls_back_to_the_last_good_pattern() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write("p.py", "pattern = nl.Pattern('good', decay=0.4)");
    let mut host = start(&p);
    let cases = [
        ("frame.color[:, 0] = 1 / 0", "ZeroDivisionError"),
        (
            "frame.color = np.zeros((frame.count - 1, 3))",
            "expected shape (99, 3), got (98, 3)",
        ),
        ("frame.color[:] = np.nan", "not finite"),
        ("frame.color = 'red'", "Frame.color"),
        ("frame.color[:] = -1.0", "negative"),
    ];
    for (line, want) in cases {
        d.write(
            "p.py",
            &format!(
                "pattern = nl.Pattern('bad', decay=0.9)\n@pattern.on_frame\ndef f(frame):\n    {line}"
            ),
        );
        let (ev, _) = wait_event(&mut host, Duration::from_secs(3));
        assert!(matches!(ev.as_slice(), [HostEvent::Activated(s)] if s.name == "bad"));
        let mut a = arrays(99);
        let out = host.run_frame(0.0, 0.01, &mut a, &[]);
        let HookOutcome::Fault(e) = out else {
            panic!("{line}: {out:?}")
        };
        let msg = e.to_string();
        assert!(msg.contains(want), "{line}: {msg}");
        if want == "ZeroDivisionError" {
            assert_eq!(e.line, Some(6), "the line in the pattern file: {msg}");
            assert!(e.traceback.contains("Traceback"), "{msg}");
        }
        assert_eq!(host.active().unwrap().name, "good");
        assert_eq!(host.params().decay, 0.4);
        assert!(
            a.color.iter().all(|&c| c == 0.25),
            "the engine's colours are kept"
        );
    }
}

#[test]
fn an_endless_hook_is_interrupted_within_its_budget_and_the_show_goes_on() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write("p.py", "pattern = nl.Pattern('good')");
    let mut host = start(&p);
    d.write(
        "p.py",
        "pattern = nl.Pattern('loop')\n@pattern.on_frame\ndef f(frame):\n    while True:\n        pass",
    );
    let (ev, _) = wait_event(&mut host, Duration::from_secs(3));
    assert!(matches!(ev.as_slice(), [HostEvent::Activated(_)]));
    let mut a = arrays(10);
    let t0 = Instant::now();
    let out = host.run_frame(0.0, 0.01, &mut a, &[]);
    let waited = t0.elapsed();
    assert!(
        matches!(&out, HookOutcome::Fault(e) if e.message.contains("overran its budget of 500 ms")),
        "{out:?}"
    );
    // The frame waited the budget, not longer (the loop itself never ends on its own).
    assert!(
        waited >= Duration::from_millis(500) && waited < Duration::from_millis(1500),
        "{waited:?}"
    );
    // Reported with where the hook was when it was interrupted, and its traceback.
    let HookOutcome::Fault(e) = out else {
        unreachable!()
    };
    assert!(matches!(e.line, Some(6 | 7)), "{e}");
    assert!(
        e.traceback.contains("Traceback") && e.traceback.contains("TimeoutError"),
        "{e}"
    );
    assert_eq!(host.active().unwrap().name, "good");
    // The interrupted loop ends; a new pattern with hooks then runs normally.
    d.write(
        "p.py",
        "pattern = nl.Pattern('after')\n@pattern.on_frame\ndef f(frame):\n    frame.color[:] = 1.0",
    );
    let (ev, _) = wait_event(&mut host, Duration::from_secs(3));
    assert!(
        matches!(ev.as_slice(), [HostEvent::Activated(s)] if s.name == "after"),
        "{ev:?}"
    );
    let mut a = arrays(10);
    assert_eq!(host.run_frame(0.0, 0.01, &mut a, &[]), HookOutcome::Ran);
    assert!(a.color.iter().all(|&c| c == 1.0));
}

#[test]
fn an_endless_loop_at_load_is_interrupted_too() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write("p.py", "pattern = nl.Pattern('good')");
    let mut host = start(&p);
    d.write("p.py", "while True:\n    pass");
    let (ev, waited) = wait_event(&mut host, Duration::from_secs(6));
    let msg = fault_message(&ev);
    assert!(msg.contains("TimeoutError"), "{msg}");
    assert!(waited < Duration::from_secs(4), "{waited:?}");
    assert_eq!(host.active().unwrap().name, "good");
}

#[test]
fn touches_reach_on_touch_before_the_frame_hook() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write(
        "p.py",
        "pattern = nl.Pattern('t')\nseen = []\n\
         @pattern.on_touch\ndef t(touch):\n    seen.append((touch.position, touch.strength, touch.source))\n\
         @pattern.on_frame\ndef f(frame):\n    frame.color[:, 0] = len(seen)\n    frame.color[:, 1] = seen[-1][1] if seen else 0",
    );
    let mut host = start(&p);
    let touch = noctiluca_python::TouchEvent {
        position: [0.1, 0.2, 0.3],
        radius: 0.05,
        strength: 4.0,
        source: "camera",
        time: 1.0,
    };
    let mut a = arrays(5);
    assert_eq!(
        host.run_frame(1.0, 0.01, &mut a, &[touch, touch]),
        HookOutcome::Ran
    );
    assert_eq!((a.color[0], a.color[1]), (2.0, 4.0));
}

#[test]
fn a_transition_blends_to_the_next_pattern() {
    let _one = one_at_a_time();
    let d = Dir::new();
    d.write("b.py", "pattern = nl.Pattern('b', decay=1.1)");
    let p = d.write(
        "a.py",
        "pattern = nl.Pattern('a', decay=0.1)\npattern.then('b.py', after=1.0, blend=2.0)",
    );
    let mut host = start(&p);
    assert!(host.update(0.5).is_empty());
    assert_eq!(host.params().decay, 0.1);
    // At t = 1 s the next pattern is requested; it arrives within a few updates.
    let t0 = Instant::now();
    let mut ev = host.update(1.0);
    while ev.is_empty() && t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(5));
        ev = host.update(1.0);
    }
    assert!(
        matches!(ev.as_slice(), [HostEvent::Activated(s)] if s.name == "b"),
        "{ev:?}"
    );
    host.update(2.0);
    assert!(
        (host.params().decay - 0.6).abs() < 1e-5,
        "{}",
        host.params().decay
    );
    host.update(3.5);
    assert!((host.params().decay - 1.1).abs() < 1e-6);
}

#[test]
fn a_missing_pattern_file_runs_the_defaults_until_it_appears() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.0.path().join("later.py");
    let (mut host, events) = PatternHost::start(&p, config());
    assert!(
        matches!(events.as_slice(), [HostEvent::Fault { .. }]),
        "{events:?}"
    );
    assert!(host.active().is_none());
    assert_eq!(host.params(), noctiluca_python::GlowParams::default());
    d.write("later.py", "pattern = nl.Pattern('later', decay=0.3)");
    let (ev, _) = wait_event(&mut host, Duration::from_secs(3));
    assert!(
        matches!(ev.as_slice(), [HostEvent::Activated(s)] if s.name == "later"),
        "{ev:?}"
    );
}

/// A pattern blocked at load where Python cannot interrupt it (a long `time.sleep`) is a
/// fault said at once, not a silent run with the defaults; and `os._exit` or `sys.exit`
/// in a pattern is a fault, never the end of the installation.
#[test]
fn a_load_that_never_finishes_and_a_pattern_that_exits_are_faults() {
    let _one = one_at_a_time();
    let d = Dir::new();
    let p = d.write(
        "sleepy.py",
        "import time\ntime.sleep(3)\npattern = nl.Pattern('late')",
    );
    let (host, events) = PatternHost::start(
        &p,
        HostConfig {
            load_budget: Duration::from_millis(300),
            ..config()
        },
    );
    let msg = fault_message(&events);
    assert!(msg.contains("did not finish loading within"), "{msg}");
    assert!(host.active().is_none());
    drop(host);
    for (file, body, says) in [
        (
            "exit.py",
            "import os\nos._exit(0)\npattern = nl.Pattern('x')",
            "os._exit(0) called",
        ),
        (
            "sysexit.py",
            "import sys\nsys.exit(3)\npattern = nl.Pattern('x')",
            "SystemExit",
        ),
    ] {
        let p = d.write(file, body);
        let (_host, events) = PatternHost::start(&p, config());
        let msg = fault_message(&events);
        assert!(msg.contains(says), "{file}: {msg}");
    }
}
