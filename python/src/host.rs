//! The embedded interpreter that runs an installation's pattern: loading, hot reload,
//! transitions, hooks under a time budget, and faults that never stop the show.
//!
//! All Python runs on one worker thread. The engine sends it requests and waits for a
//! reply at most the hook budget; a hook that overruns is interrupted with an
//! asynchronous `TimeoutError` (checked by the interpreter between bytecodes), so an
//! infinite `while True:` loop ends within a few milliseconds of its budget. Whatever goes
//! wrong (syntax error, exception, wrong type, wrong shape, overrun) the engine keeps the
//! last pattern that worked and reports the error with its Python traceback.
use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::sync::{Arc, Mutex, Once};
use std::time::{Duration, Instant};

use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::api::{FrameArrays, PyFrame, PyPattern, PyTouch, checked_colors, load_source};
use crate::params::GlowParams;

/// A pattern that failed: where, what, and the Python traceback.
#[derive(Clone, Debug, PartialEq)]
pub struct PatternError {
    pub path: PathBuf,
    /// Line in `path` (the innermost frame of the traceback in that file), if known.
    pub line: Option<u32>,
    /// One line: the exception type and message.
    pub message: String,
    /// The formatted Python traceback (empty for errors raised by the engine itself).
    pub traceback: String,
}

impl fmt::Display for PatternError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}: {}", self.path.display(), self.message)?,
            None => write!(f, "{}: {}", self.path.display(), self.message)?,
        }
        if !self.traceback.is_empty() {
            write!(f, "\n{}", self.traceback.trim_end())?;
        }
        Ok(())
    }
}

impl std::error::Error for PatternError {}

/// What a loaded pattern declares (the Python objects stay on the worker).
#[derive(Clone, Debug, PartialEq)]
pub struct PatternSpec {
    pub name: String,
    pub path: PathBuf,
    pub params: GlowParams,
    pub frame_hook: bool,
    pub touch_hook: bool,
    /// `(after, blend)` seconds of a `then(...)` transition.
    pub next: Option<(f32, f32)>,
}

/// A touch handed to `on_touch` hooks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TouchEvent {
    pub position: [f32; 3],
    pub radius: f32,
    pub strength: f32,
    pub source: &'static str,
    pub time: f64,
}

/// Timing of the host.
#[derive(Clone, Copy, Debug)]
pub struct HostConfig {
    /// Longest a frame waits for the hooks before it goes on without them.
    pub hook_budget: Duration,
    /// Longest a pattern file may take to run when it is loaded.
    pub load_budget: Duration,
    /// How often the pattern file is checked for changes (hot reload).
    pub reload_interval: Duration,
}

impl Default for HostConfig {
    fn default() -> Self {
        HostConfig {
            hook_budget: Duration::from_millis(20),
            load_budget: Duration::from_secs(2),
            reload_interval: Duration::from_millis(200),
        }
    }
}

/// What happened to the pattern in one [`PatternHost::update`].
#[derive(Clone, Debug, PartialEq)]
pub enum HostEvent {
    /// A pattern (first load, hot reload or transition) became active.
    Activated(PatternSpec),
    /// A load, reload or hook failed; the pattern named in `kept` goes on.
    Fault { error: PatternError, kept: String },
}

/// How a frame's hook call went.
#[derive(Clone, Debug, PartialEq)]
pub enum HookOutcome {
    /// No hook in the active pattern (nothing was sent to Python).
    None,
    /// The hook ran; `FrameArrays::color` holds its colours.
    Ran,
    /// The worker is still busy with an interrupted call; the frame went on without it.
    Skipped,
    /// The hook failed; the host fell back to the last good pattern.
    Fault(PatternError),
}

enum Request {
    Load {
        key: u64,
        path: PathBuf,
        source: String,
    },
    /// Loads the `then(...)` target of pattern `from` under `key`.
    Next {
        from: u64,
        key: u64,
    },
    Frame {
        key: u64,
        time: f64,
        dt: f32,
        arrays: Box<FrameArrays>,
        touches: Vec<TouchEvent>,
    },
    Forget {
        key: u64,
    },
}

enum Reply {
    /// The worker has warmed up (NumPy imported) and serves requests.
    Ready,
    Loaded {
        key: u64,
        result: Result<PatternSpec, PatternError>,
    },
    Frame {
        arrays: Box<FrameArrays>,
        result: Result<(), PatternError>,
    },
}

/// The worker's Python thread id and the call it is in (for the interrupt).
struct Watch {
    thread: Mutex<Option<std::os::raw::c_ulong>>,
    call: Mutex<Option<u64>>,
}

#[derive(Clone)]
struct Active {
    key: u64,
    spec: PatternSpec,
    since: f64,
    /// Its hooks failed and are no longer run.
    hooks_dropped: bool,
}

/// The engine's side of the pattern runtime.
pub struct PatternHost {
    config: HostConfig,
    tx: Sender<Request>,
    /// In a mutex only so the host is `Sync` (an ECS resource); one thread uses it.
    rx: Mutex<Receiver<Reply>>,
    watch: Arc<Watch>,
    next_key: u64,
    active: Option<Active>,
    last_good: Option<Active>,
    blend: Option<(GlowParams, f64, f32)>,
    /// The file whose edits are reloaded, and the content last seen there.
    watched: Option<(PathBuf, String)>,
    last_check: Instant,
    /// A load or transition in flight: key, started, and the blend (transitions only).
    loading: Option<(u64, Instant, Option<f32>)>,
    /// The worker is inside a call the engine gave up on.
    stuck: bool,
    arrays: Option<Box<FrameArrays>>,
    fallback: GlowParams,
    time: f64,
    /// Events of loads that finished while a frame hook was waited for, reported by the
    /// next [`PatternHost::update`] (a frame's outcome carries only its hook's own).
    pending: Vec<HostEvent>,
}

/// How long an interrupted frame hook is given to end and report where it was. It usually
/// takes a few ms (Python checks for the interrupt every 5 ms); the grace is spent in full
/// only by a hook stuck inside a C call, once, before its hooks are skipped. On a loaded
/// 2-core machine, with the interpreter lock passed between threads, 100 ms left little
/// margin.
const OVERRUN_GRACE: Duration = Duration::from_millis(300);

/// The longest `PatternHost::start` waits for the worker's warm-up before it sends the
/// first load anyway (whose budget then covers the rest of the warm-up).
const WARM_UP_LIMIT: Duration = Duration::from_secs(30);

static INIT: Once = Once::new();

/// Starts the embedded interpreter once per process, with module `noctiluca` importable.
pub fn init_python() {
    INIT.call_once(|| {
        // SAFETY: Py_IsInitialized may be called at any time.
        let embedded = unsafe { pyo3::ffi::Py_IsInitialized() } == 0;
        if embedded {
            pyo3::append_to_inittab!(noctiluca);
            start_interpreter();
        }
        Python::attach(|py| {
            // Already running (the host was started from inside Python): register the
            // module directly.
            let sys = py.import("sys").expect("sys");
            let modules = sys.getattr("modules").expect("sys.modules");
            if !modules.contains("noctiluca").unwrap_or(false) {
                let m = pyo3::wrap_pymodule!(crate::noctiluca)(py);
                let _ = modules.set_item("noctiluca", m);
            }
            // A pattern must not end the installation: in the engine's own interpreter
            // `os._exit` raises instead (`sys.exit` raises SystemExit, a fault like any
            // other). Patterns are trusted code all the same (the README says so).
            if embedded {
                let _ = py.run(
                    c"import os as _os\n\
                      def _no_exit(status=0):\n    \
                          raise RuntimeError(f'os._exit({status}) called: a pattern cannot end the installation')\n\
                      _os._exit = _no_exit\n\
                      del _os, _no_exit\n",
                    None,
                    None,
                );
            }
            // An embedded interpreter does not see a virtualenv's packages by itself.
            if let Ok(venv) = std::env::var("VIRTUAL_ENV") {
                let code = format!(
                    "import site, sys, glob\nfor d in glob.glob({venv:?} + '/lib/python*/site-packages'):\n    site.addsitedir(d)\n"
                );
                if let Ok(c) = std::ffi::CString::new(code) {
                    let _ = py.run(&c, None, None);
                }
            }
        });
    });
}

use crate::noctiluca;

/// Whether this process has started the embedded interpreter (a scene without a pattern
/// never does).
pub fn python_started() -> bool {
    INIT.is_completed()
}

/// `Py_InitializeFromConfig` with the build interpreter's home (unless `PYTHONHOME` says
/// otherwise) and without Python's signal handlers (the engine handles SIGINT/SIGTERM).
fn start_interpreter() {
    use pyo3::ffi;
    let home = option_env!("NOCTILUCA_PYTHON_HOME").unwrap_or("");
    // SAFETY: the documented PyConfig sequence, before any other use of the interpreter;
    // the thread state is released at the end as `Python::initialize` does.
    unsafe {
        let mut config = std::mem::MaybeUninit::<ffi::PyConfig>::uninit();
        ffi::PyConfig_InitPythonConfig(config.as_mut_ptr());
        let mut config = config.assume_init();
        config.install_signal_handlers = 0;
        if std::env::var_os("PYTHONHOME").is_none()
            && !home.is_empty()
            && let Ok(h) = std::ffi::CString::new(home)
        {
            let _ = ffi::PyConfig_SetBytesString(&mut config, &mut config.home, h.as_ptr());
        }
        let status = ffi::Py_InitializeFromConfig(&config);
        ffi::PyConfig_Clear(&mut config);
        if ffi::PyStatus_Exception(status) != 0 {
            // Fall back to the default search (an error message follows at import time).
            ffi::Py_InitializeEx(0);
        }
        ffi::PyEval_SaveThread();
    }
}

impl PatternHost {
    /// Starts the worker and loads `path`, waiting for it at most the load budget. A pattern
    /// that fails to load is reported and the built-in defaults run until the file is fixed
    /// (the host keeps watching it).
    pub fn start(path: &Path, config: HostConfig) -> (PatternHost, Vec<HostEvent>) {
        init_python();
        let (tx, worker_rx) = channel();
        let (worker_tx, rx) = channel();
        let watch = Arc::new(Watch {
            thread: Mutex::new(None),
            call: Mutex::new(None),
        });
        let w = watch.clone();
        std::thread::Builder::new()
            .name("noctiluca-python".into())
            .spawn(move || worker(worker_rx, worker_tx, w))
            .expect("spawn the Python worker");
        let mut host = PatternHost {
            config,
            tx,
            rx: Mutex::new(rx),
            watch,
            next_key: 0,
            active: None,
            last_good: None,
            blend: None,
            watched: None,
            last_check: Instant::now(),
            loading: None,
            stuck: false,
            arrays: Some(Box::default()),
            fallback: GlowParams::default(),
            time: 0.0,
            pending: Vec::new(),
        };
        // The load budget is the pattern's: it starts once the worker has warmed up (its
        // NumPy import takes ~100 ms here, seconds on a slow disk or a loaded machine).
        let _ = host.recv(Some(WARM_UP_LIMIT));
        let mut events = Vec::new();
        match std::fs::read_to_string(path) {
            Ok(source) => {
                host.request_load(path, source);
                host.wait_for_load(&mut events);
            }
            Err(e) => {
                host.watched = Some((path.to_path_buf(), String::new()));
                events.push(HostEvent::Fault {
                    error: PatternError {
                        path: path.to_path_buf(),
                        line: None,
                        message: format!("cannot read the pattern file: {e}"),
                        traceback: String::new(),
                    },
                    kept: "built-in defaults".into(),
                });
            }
        }
        (host, events)
    }

    /// Switches to the pattern file at `path` (a control surface's request): loaded as a
    /// hot reload is, and watched for edits from then on. A file that fails to load keeps
    /// what runs now, reported as a fault by [`update`](Self::update).
    pub fn switch(&mut self, path: &Path) -> Result<(), PatternError> {
        let source = std::fs::read_to_string(path).map_err(|e| PatternError {
            path: path.to_path_buf(),
            line: None,
            message: format!("cannot read the pattern file: {e}"),
            traceback: String::new(),
        })?;
        self.request_load(path, source);
        Ok(())
    }

    /// The active pattern, if one loaded.
    pub fn active(&self) -> Option<&PatternSpec> {
        self.active.as_ref().map(|a| &a.spec)
    }

    /// The declarative parameters to run now (blended during a transition).
    pub fn params(&self) -> GlowParams {
        let Some(a) = &self.active else {
            return self.fallback.clone();
        };
        match &self.blend {
            Some((from, t0, dur)) if *dur > 0.0 => {
                let t = ((self.time - t0) / *dur as f64) as f32;
                GlowParams::blend(from, &a.spec.params, t)
            }
            _ => a.spec.params.clone(),
        }
    }

    /// Whether a hook wants the particle state this frame.
    pub fn wants_frame(&self) -> bool {
        self.active
            .as_ref()
            .is_some_and(|a| a.spec.frame_hook || a.spec.touch_hook)
            && !self.stuck
    }

    /// Checks for edits of the pattern file, finishes loads and transitions; `time` is
    /// the simulation time in seconds.
    pub fn update(&mut self, time: f64) -> Vec<HostEvent> {
        self.time = time;
        let mut events = std::mem::take(&mut self.pending);
        self.drain(&mut events, None);
        if let Some((_, started, _)) = self.loading
            && started.elapsed() > self.config.load_budget
            && !self.stuck
        {
            self.interrupt();
        }
        if self.loading.is_none() && self.last_check.elapsed() >= self.config.reload_interval {
            self.last_check = Instant::now();
            if let Some((path, seen)) = &self.watched
                && let Ok(now) = std::fs::read_to_string(path)
                && &now != seen
            {
                let path = path.clone();
                self.request_load(&path, now);
            }
        }
        if self.loading.is_none()
            && !self.stuck
            && let Some(a) = &self.active
            && let Some((after, blend)) = a.spec.next
            && time - a.since >= after as f64
        {
            let from = a.key;
            let key = self.key();
            self.loading = Some((key, Instant::now(), Some(blend)));
            let _ = self.tx.send(Request::Next { from, key });
        }
        events
    }

    /// Runs the active pattern's hooks on `arrays` (per particle id; `color` holds the
    /// declarative colours and receives the hook's), waiting at most the hook budget.
    pub fn run_frame(
        &mut self,
        time: f64,
        dt: f32,
        arrays: &mut FrameArrays,
        touches: &[TouchEvent],
    ) -> HookOutcome {
        let mut pending = std::mem::take(&mut self.pending);
        self.drain(&mut pending, None);
        self.pending = pending;
        let mut events = Vec::new();
        let Some(a) = &self.active else {
            return HookOutcome::None;
        };
        if !(a.spec.frame_hook || a.spec.touch_hook) {
            return HookOutcome::None;
        }
        if self.stuck || self.loading.is_some() {
            return HookOutcome::Skipped;
        }
        let key = a.key;
        let mut buf = self.arrays.take().unwrap_or_default();
        std::mem::swap(&mut *buf, arrays);
        let _ = self.tx.send(Request::Frame {
            key,
            time,
            dt,
            arrays: buf,
            touches: touches.to_vec(),
        });
        let deadline = Instant::now() + self.config.hook_budget;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.recv(Some(left)) {
                Ok(Reply::Frame {
                    arrays: back,
                    result,
                }) => {
                    let mut back = back;
                    std::mem::swap(&mut *back, arrays);
                    self.arrays = Some(back);
                    return match result {
                        Ok(()) => HookOutcome::Ran,
                        Err(e) => {
                            // `arrays.color` came back unchanged: the declarative colours.
                            self.fault(e, &mut events);
                            HookOutcome::Fault(last_error(&events))
                        }
                    };
                }
                Ok(other) => self.handle_later(other),
                Err(RecvTimeoutError::Timeout) => {
                    self.interrupt();
                    let e = self.overrun(arrays);
                    self.fault(e, &mut events);
                    return HookOutcome::Fault(last_error(&events));
                }
                Err(RecvTimeoutError::Disconnected) => {
                    self.stuck = true;
                    return HookOutcome::Skipped;
                }
            }
        }
    }

    /// The error of a frame hook that overran and was just interrupted. The interrupted
    /// call usually ends within a few milliseconds ([`OVERRUN_GRACE`] at most is waited
    /// for): its `TimeoutError` then gives the traceback and the line the hook was at, and
    /// `arrays` comes back with the colours it went out with. A hook stuck where Python
    /// cannot interrupt it (inside a C call) is reported without them.
    fn overrun(&mut self, arrays: &mut FrameArrays) -> PatternError {
        let path = self
            .active
            .as_ref()
            .map(|a| a.spec.path.clone())
            .unwrap_or_default();
        let mut e = PatternError {
            path,
            line: None,
            message: format!(
                "the frame hook overran its budget of {} ms and was interrupted",
                self.config.hook_budget.as_millis()
            ),
            traceback: String::new(),
        };
        let deadline = Instant::now() + OVERRUN_GRACE;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.recv(Some(left)) {
                Ok(Reply::Frame {
                    arrays: mut back,
                    result,
                }) => {
                    std::mem::swap(&mut *back, arrays);
                    self.arrays = Some(back);
                    self.stuck = false;
                    if let Err(interrupted) = result {
                        e.line = interrupted.line;
                        e.traceback = interrupted.traceback;
                    }
                    return e;
                }
                // (A load cannot be in flight: frames are not sent while one is.)
                Ok(other) => self.handle_later(other),
                Err(_) => {
                    e.message.push_str(
                        "; it is still running (inside a call Python cannot interrupt), and no hook runs until it returns",
                    );
                    // The input arrays are with the worker; the caller keeps the colours it had.
                    arrays.resize(0);
                    return e;
                }
            }
        }
    }

    /// The next reply, waiting up to `wait` (none: only one that is there).
    fn recv(&self, wait: Option<Duration>) -> Result<Reply, RecvTimeoutError> {
        let rx = self.rx.lock().expect("reply channel");
        match wait {
            Some(w) => rx.recv_timeout(w),
            None => rx.try_recv().map_err(|e| match e {
                std::sync::mpsc::TryRecvError::Empty => RecvTimeoutError::Timeout,
                std::sync::mpsc::TryRecvError::Disconnected => RecvTimeoutError::Disconnected,
            }),
        }
    }

    fn key(&mut self) -> u64 {
        self.next_key += 1;
        self.next_key
    }

    fn request_load(&mut self, path: &Path, source: String) {
        let key = self.key();
        self.watched = Some((path.to_path_buf(), source.clone()));
        self.loading = Some((key, Instant::now(), None));
        let _ = self.tx.send(Request::Load {
            key,
            path: path.to_path_buf(),
            source,
        });
    }

    fn wait_for_load(&mut self, events: &mut Vec<HostEvent>) {
        let deadline = Instant::now() + self.config.load_budget;
        while self.loading.is_some() {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.interrupt();
                // The interrupted load reports its TimeoutError shortly.
                self.drain(events, Some(Duration::from_millis(500)));
                if let Some((_, started, _)) = self.loading
                    && let Some((path, _)) = &self.watched
                {
                    // Blocked where Python cannot interrupt it (a long `time.sleep`).
                    events.push(HostEvent::Fault {
                        error: PatternError {
                            path: path.clone(),
                            line: None,
                            message: format!(
                                "the pattern file did not finish loading within {:.1} s (it is blocked where Python cannot interrupt it, such as a long time.sleep); it becomes active if it ever finishes",
                                started.elapsed().as_secs_f64()
                            ),
                            traceback: String::new(),
                        },
                        kept: self.kept(),
                    });
                }
                return;
            }
            self.drain(events, Some(left));
        }
    }

    /// Handles replies that have arrived (waiting up to `wait` for the first).
    fn drain(&mut self, events: &mut Vec<HostEvent>, wait: Option<Duration>) {
        let mut next = self.recv(wait).ok();
        while let Some(r) = next {
            self.handle(r, events);
            next = self.recv(None).ok();
        }
    }

    /// [`handle`](Self::handle), its events kept for the next update.
    fn handle_later(&mut self, reply: Reply) {
        let mut events = Vec::new();
        self.handle(reply, &mut events);
        self.pending.append(&mut events);
    }

    fn handle(&mut self, reply: Reply, events: &mut Vec<HostEvent>) {
        match reply {
            Reply::Loaded { key, result } => {
                let mut blend = None;
                if let Some((k, _, b)) = self.loading
                    && k == key
                {
                    self.loading = None;
                    blend = b;
                }
                self.stuck = false;
                match result {
                    Ok(spec) => {
                        // A transition blends from what runs now; a reload switches at once.
                        self.blend = blend.map(|b| (self.params(), self.time, b));
                        if self.watched.as_ref().is_none_or(|w| w.0 != spec.path)
                            && let Ok(src) = std::fs::read_to_string(&spec.path)
                        {
                            self.watched = Some((spec.path.clone(), src));
                        }
                        if let Some(old) = self.last_good.take() {
                            let _ = self.tx.send(Request::Forget { key: old.key });
                        }
                        self.last_good = self.active.take();
                        self.active = Some(Active {
                            key,
                            spec: spec.clone(),
                            since: self.time,
                            hooks_dropped: false,
                        });
                        tracing::info!("pattern {:?} active ({})", spec.name, spec.path.display());
                        events.push(HostEvent::Activated(spec));
                    }
                    Err(e) => {
                        let kept = self.kept();
                        events.push(HostEvent::Fault { error: e, kept });
                        // A failed transition is not retried until the file changes.
                        if blend.is_some()
                            && let Some(a) = &mut self.active
                        {
                            a.spec.next = None;
                        }
                    }
                }
            }
            Reply::Frame { arrays, .. } => {
                // A reply to a call the engine gave up on: the worker is free again.
                self.arrays = Some(arrays);
                self.stuck = false;
            }
            // Only `start` waits for it; one that came later changes nothing.
            Reply::Ready => {}
        }
    }

    /// What runs now, in words (for "keeping …" after a fault).
    pub fn kept(&self) -> String {
        match &self.active {
            Some(a) => {
                let hooks = if a.hooks_dropped {
                    " without its hooks"
                } else {
                    ""
                };
                format!(
                    "pattern {:?} ({}){hooks}",
                    a.spec.name,
                    a.spec.path.display()
                )
            }
            None => "built-in defaults".into(),
        }
    }

    /// A hook of the active pattern failed: back to the last good pattern, or to the
    /// active one's declarative part if it is the only one.
    fn fault(&mut self, error: PatternError, events: &mut Vec<HostEvent>) {
        if let Some(good) = self.last_good.take() {
            if let Some(bad) = self.active.take() {
                let _ = self.tx.send(Request::Forget { key: bad.key });
            }
            self.active = Some(good);
        } else if let Some(a) = &mut self.active {
            a.spec.frame_hook = false;
            a.spec.touch_hook = false;
            a.hooks_dropped = true;
        }
        self.blend = None;
        let kept = self.kept();
        events.push(HostEvent::Fault { error, kept });
    }

    /// Interrupts the worker's current call with a `TimeoutError`.
    fn interrupt(&mut self) {
        self.stuck = true;
        let watch = self.watch.clone();
        // From another thread: that one waits for the interpreter lock, not the engine.
        std::thread::spawn(move || {
            Python::attach(|_| {
                let thread = *watch.thread.lock().expect("watch");
                let call = watch.call.lock().expect("watch");
                if let (Some(t), Some(_)) = (thread, *call) {
                    // SAFETY: attached to the interpreter; `t` is the worker's thread id.
                    unsafe {
                        pyo3::ffi::PyThreadState_SetAsyncExc(t as _, pyo3::ffi::PyExc_TimeoutError);
                    }
                }
            })
        });
    }
}

fn last_error(events: &[HostEvent]) -> PatternError {
    events
        .iter()
        .rev()
        .find_map(|e| match e {
            HostEvent::Fault { error, .. } => Some(error.clone()),
            _ => None,
        })
        .expect("a fault was recorded")
}

impl Drop for PatternHost {
    fn drop(&mut self) {
        // Closing the channel ends the worker once it is idle.
        if self.stuck {
            self.interrupt();
        }
    }
}

// ------------------------------------------------------------------------- the worker

fn worker(rx: Receiver<Request>, tx: Sender<Reply>, watch: Arc<Watch>) {
    // SAFETY: attached; returns this thread's id for PyThreadState_SetAsyncExc.
    let me = Python::attach(|py| {
        // Warm up NumPy (its import and C API take ~100 ms once): the first frame hook
        // must not pay for it inside its budget. Without NumPy, hooks fail later with a
        // clear ImportError; declarative patterns do not need it.
        if py.import("numpy").is_ok() {
            let _ = numpy::PyArray1::<f32>::zeros(py, 1, false);
        }
        // And the traceback module that `error` formats with: an interrupted hook's report
        // must not wait for its first import (tens of ms on a loaded machine).
        let _ = py.import("traceback");
        unsafe { pyo3::ffi::PyThread_get_thread_ident() }
    });
    *watch.thread.lock().expect("watch") = Some(me);
    if tx.send(Reply::Ready).is_err() {
        return;
    }
    let mut patterns: HashMap<u64, Py<PyPattern>> = HashMap::new();
    let mut call_id = 0u64;
    // Detached while waiting: the interpreter lock is held only while Python runs.
    while let Ok(req) = rx.recv() {
        call_id += 1;
        let reply = Python::attach(|py| {
            *watch.call.lock().expect("watch") = Some(call_id);
            let reply = serve(py, req, &mut patterns);
            *watch.call.lock().expect("watch") = None;
            // An interrupt that arrived after the call ended must not hit the next one.
            // SAFETY: attached; a NULL exception clears a pending asynchronous one.
            unsafe {
                pyo3::ffi::PyThreadState_SetAsyncExc(me as _, std::ptr::null_mut());
            }
            reply
        });
        if let Some(r) = reply
            && tx.send(r).is_err()
        {
            break;
        }
    }
}

fn serve(
    py: Python<'_>,
    req: Request,
    patterns: &mut HashMap<u64, Py<PyPattern>>,
) -> Option<Reply> {
    match req {
        Request::Load { key, path, source } => {
            let result = load_source(py, &source, &path)
                .map_err(|e| error(py, &e, &path))
                .map(|p| {
                    let spec = spec(&p, &path);
                    patterns.insert(key, p.unbind());
                    spec
                });
            Some(Reply::Loaded { key, result })
        }
        Request::Next { from, key } => {
            let result = next_pattern(py, patterns, from).map(|(p, path)| {
                let spec = spec(&p, &path);
                patterns.insert(key, p.unbind());
                spec
            });
            Some(Reply::Loaded { key, result })
        }
        Request::Frame {
            key,
            time,
            dt,
            mut arrays,
            touches,
        } => {
            let result = match patterns.get(&key) {
                Some(p) => run_hooks(py, p.bind(py), time, dt, &mut arrays, &touches),
                None => Ok(()),
            };
            Some(Reply::Frame { arrays, result })
        }
        Request::Forget { key } => {
            patterns.remove(&key);
            None
        }
    }
}

fn spec(p: &Bound<'_, PyPattern>, path: &Path) -> PatternSpec {
    let b = p.borrow();
    PatternSpec {
        name: if b.name.is_empty() {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        } else {
            b.name.clone()
        },
        path: path.to_path_buf(),
        params: b.params.clone(),
        frame_hook: b.on_frame.is_some(),
        touch_hook: b.on_touch.is_some(),
        next: b.next.as_ref().map(|t| (t.after, t.blend)),
    }
}

fn next_pattern<'py>(
    py: Python<'py>,
    patterns: &HashMap<u64, Py<PyPattern>>,
    from: u64,
) -> Result<(Bound<'py, PyPattern>, PathBuf), PatternError> {
    let p = patterns.get(&from).ok_or_else(|| PatternError {
        path: PathBuf::new(),
        line: None,
        message: "transition from a pattern that is gone".into(),
        traceback: String::new(),
    })?;
    let p = p.bind(py).borrow();
    let t = p.next.as_ref().expect("a transition was declared");
    let target = t.target.bind(py);
    if let Ok(s) = target.cast::<PyString>() {
        let rel = PathBuf::from(s.to_string_lossy().as_ref());
        // Relative to the file of the pattern that declared the transition.
        let base = p.source_file.clone().unwrap_or_default();
        let path = if rel.is_absolute() {
            rel
        } else {
            base.parent().map(|d| d.join(&rel)).unwrap_or(rel)
        };
        let source = std::fs::read_to_string(&path).map_err(|e| PatternError {
            path: path.clone(),
            line: None,
            message: format!("cannot read the pattern file: {e}"),
            traceback: String::new(),
        })?;
        let loaded = load_source(py, &source, &path).map_err(|e| error(py, &e, &path))?;
        Ok((loaded, path))
    } else {
        let next = target
            .cast::<PyPattern>()
            .map_err(|_| PatternError {
                path: PathBuf::new(),
                line: None,
                message: "then(): target is not a Pattern".into(),
                traceback: String::new(),
            })?
            .clone();
        let path = p.source_file.clone().unwrap_or_default();
        if next.borrow().source_file.is_none() {
            next.borrow_mut().source_file = Some(path.clone());
        }
        Ok((next, path))
    }
}

fn run_hooks(
    py: Python<'_>,
    p: &Bound<'_, PyPattern>,
    time: f64,
    dt: f32,
    arrays: &mut FrameArrays,
    touches: &[TouchEvent],
) -> Result<(), PatternError> {
    let b = p.borrow();
    let path = b.source_file.clone().unwrap_or_default();
    if let Some(h) = &b.on_touch {
        for t in touches {
            let touch = PyTouch {
                position: (t.position[0], t.position[1], t.position[2]),
                radius: t.radius,
                strength: t.strength,
                source: t.source.to_string(),
                time: t.time,
            };
            h.call1(py, (touch,)).map_err(|e| error(py, &e, &path))?;
        }
    }
    if let Some(h) = &b.on_frame {
        let n = arrays.len();
        let frame = Bound::new(
            py,
            PyFrame::from_arrays(py, time, dt, arrays).map_err(|e| error(py, &e, &path))?,
        )
        .map_err(|e| error(py, &e, &path))?;
        h.call1(py, (&frame,)).map_err(|e| error(py, &e, &path))?;
        let colors = checked_colors(py, frame.borrow().color.bind(py), n)
            .map_err(|e| error(py, &e, &path))?;
        arrays.color.copy_from_slice(&colors);
    }
    Ok(())
}

/// A Python exception as a [`PatternError`]: message, traceback, and the line in `path`.
fn error(py: Python<'_>, e: &PyErr, path: &Path) -> PatternError {
    let message = e.to_string();
    let mut line = None;
    let mut traceback = String::new();
    if let Ok(tb) = py.import("traceback") {
        if let Ok(lines) = tb
            .call_method1(
                "format_exception",
                (e.get_type(py), e.value(py), e.traceback(py)),
            )
            .and_then(|l| l.extract::<Vec<String>>())
        {
            traceback = lines.concat();
        }
        // The innermost frame in the pattern file; a SyntaxError carries its own line.
        if let Ok(frames) = tb
            .call_method1("extract_tb", (e.traceback(py),))
            .and_then(|f| f.extract::<Vec<Bound<'_, PyAny>>>())
        {
            let want = path.display().to_string();
            for f in frames.iter().rev() {
                let file: Option<String> =
                    f.getattr("filename").ok().and_then(|x| x.extract().ok());
                if file.as_deref() == Some(want.as_str()) {
                    line = f.getattr("lineno").ok().and_then(|x| x.extract().ok());
                    break;
                }
            }
        }
    }
    if e.is_instance_of::<pyo3::exceptions::PySyntaxError>(py) {
        line = e
            .value(py)
            .getattr("lineno")
            .ok()
            .and_then(|x| x.extract().ok());
    }
    PatternError {
        path: path.to_path_buf(),
        line,
        message,
        traceback,
    }
}
