#!/usr/bin/env python3
"""Peer benchmark: SPlisHSPlasH (PyPI `pysplishsplash`) on the Noctiluca reference dam break.

Scene (docs/validation.md): closed tank [0,2]x[0,1.5]x[0,0.5] m, y up, g = 9.81 m/s^2;
water block [0,0.5]x[0,1.0]x[0,0.5] m at the x = 0 end, rho0 = 1000 kg/m^3; fluid particles on
a cubic lattice of spacing 2r starting 3r inside each block face, nx = nz = n, ny = 2n + 2,
r = 0.25/(n + 2), support radius 4r (SPlisHSPlasH's fixed choice), kinematic viscosity
0.01 m^2/s (SPlisHSPlasH "Standard" viscosity).

The script writes a scene JSON and a tank OBJ into a work folder, then runs the simulator in two
fresh child processes: the first only initialises it (this builds and caches the boundary volume
map, which takes long; see docs/pitfalls.md) and the second initialises from the cache, runs
--warmup substeps and then times --steps substeps (the timing covers only the substeps). The
time step is fixed (cflMethod 0), one substep per SimulatorBase.timeStepNoGUI() call
(numberOfStepsPerRenderUpdate 1); the substep count is checked against the simulated time.

Prints one JSON line to stdout (progress to stderr).

pysplishsplash 2.19 segfaults on import on this Debian image unless Debian's libGL.so.1 is
preloaded: the script re-executes itself with LD_PRELOAD set when needed.
"""

import argparse
import glob
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time

# ---------------------------------------------------------------------------------------------
# LD_PRELOAD of the system libGL (docs/pitfalls.md)


def _find_system_libgl():
    cands = []
    try:
        import sysconfig

        multiarch = sysconfig.get_config_var("MULTIARCH")
        if multiarch:
            cands.append(f"/usr/lib/{multiarch}/libGL.so.1")
    except Exception:
        pass
    cands += sorted(glob.glob("/usr/lib/*-linux-gnu/libGL.so.1")) + ["/usr/lib/libGL.so.1"]
    for c in cands:
        if os.path.exists(c):
            return c
    return None


def _ensure_libgl_preloaded():
    if "libGL.so" in os.environ.get("LD_PRELOAD", ""):
        return
    libgl = _find_system_libgl()
    if libgl is None:
        sys.stderr.write(
            "warning: no system libGL.so.1 found; importing pysplishsplash may segfault "
            "(apt-get install libgl1)\n"
        )
        return
    env = dict(os.environ)
    env["LD_PRELOAD"] = (libgl + " " + env.get("LD_PRELOAD", "")).strip()
    os.execve(sys.executable, [sys.executable] + sys.argv, env)


# ---------------------------------------------------------------------------------------------
# Scene

SIM_METHOD = {"wcsph": 0, "dfsph": 4}  # SPlisHSPlasH enum: 0 WCSPH, 1 PCISPH, 2 PBF, 3 IISPH, 4 DFSPH
BOUNDARY_METHOD = {"akinci2012": 0, "koschier2017": 1, "bender2019": 2}

TANK = (2.0, 1.5, 0.5)
BLOCK = (0.5, 1.0, 0.5)

# The faces of SPlisHSPlasH's data/models/UnitBox.obj (outward normals), vertices mapped onto
# the tank [0,2]x[0,1.5]x[0,0.5]; "mapInvert" keeps the fluid inside.
_BOX_V = [(-1, -1, 1), (1, -1, 1), (-1, 1, 1), (1, 1, 1), (-1, 1, -1), (1, 1, -1), (-1, -1, -1), (1, -1, -1)]
_BOX_F = [(1, 2, 3), (3, 2, 4), (3, 4, 5), (5, 4, 6), (5, 6, 7), (7, 6, 8),
          (7, 8, 1), (1, 8, 2), (2, 8, 4), (4, 8, 6), (7, 1, 5), (5, 1, 3)]


def default_dt(n):
    # Same rule as bench/peers/salva: 0.5 ms at n = 17, scaled with the particle radius.
    return 0.5e-3 * 19.0 / (n + 2.0)


def reference_lattice(n):
    r = 0.25 / (n + 2)
    counts = (n, 2 * n + 2, n)
    return r, counts


def write_tank_obj(path):
    with open(path, "w") as f:
        f.write("# Noctiluca reference dam-break tank [0,2]x[0,1.5]x[0,0.5]\n")
        for v in _BOX_V:
            x = [0.5 * (c + 1) * e for c, e in zip(v, TANK)]
            f.write("v %.6f %.6f %.6f\n" % tuple(x))
        for t in _BOX_F:
            f.write("f %d %d %d\n" % t)


def make_scene(args, tank_obj):
    r, _ = reference_lattice(args.n)
    dt = args.dt
    total = args.warmup + args.steps
    # SPlisHSPlasH's FluidBlocks (denseMode 0) put the first particle 2r inside the block box
    # and fill it with round(L / 2r) - 1 particles per axis; a box shrunk by r on every face
    # therefore reproduces the reference lattice exactly (3r inside, n x (2n+2) x n particles).
    # The script checks the generated positions against the reference lattice.
    block_start = [r, r, r]
    block_end = [BLOCK[0] - r, BLOCK[1] - r, BLOCK[2] - r]
    adaptive = args.sim_time is not None
    cfg = {
        "particleRadius": r,
        "numberOfStepsPerRenderUpdate": 1,
        "simulationMethod": SIM_METHOD[args.solver],
        "gravitation": [0, -9.81, 0],
        "timeStepSize": dt,
        "cflMethod": 1 if adaptive else 0,
        "cflFactor": args.cfl if adaptive else 1,
        "cflMinTimeStepSize": args.dt_min if adaptive else dt,
        "cflMaxTimeStepSize": args.dt_max if adaptive else dt,
        "boundaryHandlingMethod": BOUNDARY_METHOD[args.boundary],
        "enableZSort": True,
        "enablePartioExport": False,
        "enableVTKExport": False,
        "enableRigidBodyExport": False,
        "enableRigidBodyVTKExport": False,
        "enableStateExport": False,
        "dataExportFPS": 0,
    }
    if args.solver == "dfsph":
        cfg["DFSPH"] = {
            "minIterations": args.min_iter,
            "maxIterations": args.max_iter,
            "maxError": args.max_error,  # percent
            "maxIterationsV": args.max_iter,
            "maxErrorV": args.max_error_v,  # percent
            "enableDivergenceSolver": True,
        }
    else:
        cfg["WCSPH"] = {"stiffness": args.stiffness, "exponent": args.exponent}
        # older scene files put these at the top level of Configuration
        cfg["stiffness"] = args.stiffness
        cfg["exponent"] = args.exponent
    wall = {
        "geometryFile": tank_obj,
        "translation": [0, 0, 0],
        "rotationAxis": [1, 0, 0],
        "rotationAngle": 0,
        "scale": [1, 1, 1],
        "color": [0.1, 0.4, 0.6, 1.0],
        "isDynamic": False,
        "isWall": True,
        "mapInvert": True,
        "mapThickness": 0.0,
        "mapResolution": args.map_resolution,
        "samplingMode": 1,
    }
    return {
        "Configuration": cfg,
        "Materials": [
            {
                "id": "Fluid",
                "density0": 1000,
                "viscosityMethod": 1,  # Standard
                "viscosity": args.viscosity,
                "Standard viscosity": {"viscosity": args.viscosity},
                "viscosityBoundary": 0.0,
            }
        ],
        "RigidBodies": [wall],
        "FluidBlocks": [
            {
                "denseMode": 0,
                "start": block_start,
                "end": block_end,
                "translation": [0, 0, 0],
                "scale": [1, 1, 1],
            }
        ],
    }


# ---------------------------------------------------------------------------------------------
# Child: one simulator process


def check_lattice(sph, n):
    """Fluid positions after the first substep against the reference lattice."""
    r, counts = reference_lattice(n)
    fm = sph.Simulation.getCurrent().getFluidModel(0)
    nfluid = fm.numActiveParticles()
    expected = counts[0] * counts[1] * counts[2]
    out = {"particles": nfluid, "expected_particles": expected}
    if nfluid != expected:
        out["lattice_matches_reference"] = False
        return out
    lo = [math.inf] * 3
    hi = [-math.inf] * 3
    for i in range(nfluid):
        p = fm.getPosition(i)
        for a in range(3):
            lo[a] = min(lo[a], float(p[a]))
            hi[a] = max(hi[a], float(p[a]))
    want_lo = [3 * r] * 3
    want_hi = [3 * r + 2 * r * (c - 1) for c in counts]
    # after one substep (the initial pressure push moves the outer particles by up to ~0.1r);
    # a lattice shifted by r or with other counts fails this
    ok = all(abs(a - b) < 0.25 * r for a, b in zip(lo + hi, want_lo + want_hi))
    out["lattice_matches_reference"] = ok
    out["lattice"] = {"min": [round(x, 6) for x in lo], "max": [round(x, 6) for x in hi]}
    return out


def state_summary(sph):
    fm = sph.Simulation.getCurrent().getFluidModel(0)
    nfluid = fm.numActiveParticles()
    vmax = 0.0
    vsum = 0.0
    finite = True
    r = sph.Simulation.getCurrent().getParticleRadius()
    outside = 0
    ymin = math.inf
    for i in range(nfluid):
        p = fm.getPosition(i)
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        ymin = min(ymin, y)
        if not (-r <= x <= TANK[0] + r and -r <= y <= TANK[1] + r and -r <= z <= TANK[2] + r):
            outside += 1
        v = fm.getVelocity(i)
        sp = math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)
        if math.isfinite(sp):
            vmax = max(vmax, sp)
            vsum += sp
        else:
            finite = False
    return {"particles": nfluid, "max_speed": vmax, "mean_speed": vsum / max(nfluid, 1), "finite": finite,
            "outside_tank": outside, "min_y": ymin}


def child(args):
    import pysplishsplash as sph
    import pysplishsplash.Exec as sphexec

    adaptive = args.sim_time is not None
    total = 0 if adaptive else args.warmup + args.steps
    # SimulatorBase.timeStepNoGUI() returns without stepping once stopAt < t; with t = k*dt
    # after k substeps this stops after exactly `total` substeps.
    # (The Python binding passes stopAt on through a command line with 6 decimals, so it must
    # not be tiny: the cold run, total = 0, stops after one substep at 0.5*dt.)
    stop_at = args.sim_time if adaptive else (max(total, 1) - 0.5) * args.dt

    marks = []  # (wall clock, simulated time) after every substep

    checks = {}

    def adaptive_result():
        (w0, s0), (w1, s1) = marks[0], marks[-1]
        out = {
            "substeps": len(marks) - 1,
            "wall_s": w1 - w0,
            "sim_time_start_s": s0,
            "sim_time_end_s": s1,
            "dt": (s1 - s0) / (len(marks) - 1),
            "substeps_total": len(marks),
        }
        out.update(state_summary(sph))
        return out

    def on_substep():
        marks.append((time.perf_counter(), sph.TimeManager.getCurrent().getTime()))
        k = len(marks)
        # With adaptive steps the simulator segfaults at cleanup after its last one
        # (pysplishsplash 2.19 here), so the result is printed from the last substep.
        if adaptive and k >= 2 and marks[-1][1] >= stop_at:
            print("@@RESULT@@ " + json.dumps(adaptive_result()), flush=True)
        if k == 1 and total == 0:
            checks.update(check_lattice(sph, args.n))
        if k == total and not adaptive:
            checks.update(state_summary(sph))

    t_init0 = time.perf_counter()
    base = sphexec.SimulatorBase()
    base.init(
        sceneFile=args.scene,
        useCache=True,
        outputDir=args.outdir,
        initialPause=False,
        useGui=False,
        stopAt=stop_at,
    )
    # Driving the loop from Python (initSimulation(), getBoundarySimulator().initBoundaryData(),
    # timeStepNoGUI()) segfaults in the first substep with pysplishsplash 2.19 here; run() (the
    # C++ initSimulation + runSimulation + cleanup) works, so it runs the loop and a per-substep
    # callback takes the timestamps.
    base.setTimeStepCB(on_substep)
    t_run0 = time.perf_counter()
    base.run()
    t_run1 = time.perf_counter()

    if len(marks) < total or total == 0:
        out = {"substeps": len(marks), "init_plus_run_s": t_run1 - t_init0}
        out.update(checks)
        print("@@RESULT@@ " + json.dumps(out), flush=True)
        return

    # Wall time of the timed substeps: from the end of the last warm-up substep (or the start
    # of run() when --warmup 0, which then includes initialisation) to the end of the last one.
    if args.warmup > 0:
        w0, s0 = marks[args.warmup - 1]
    else:
        w0, s0 = t_run0, 0.0
    w1, s1 = marks[total - 1]
    wall_s = w1 - w0
    dt_used = (s1 - s0) / args.steps
    out = {
        "init_s": marks[0][0] - t_run0,  # run() start to the end of substep 1 (init + 1 step)
        "substeps": total - args.warmup,
        "substeps_total": len(marks),
        "dt": dt_used,
        "wall_s": wall_s,
        "sim_time_end_s": s1,
    }
    out.update(checks)
    print("@@RESULT@@ " + json.dumps(out), flush=True)


# ---------------------------------------------------------------------------------------------
# Parent


def run_child(args, scene, outdir, warmup, steps, log, sim_time=None):
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--scene", scene, "--outdir", outdir,
           "--n", str(args.n), "--solver", args.solver, "--warmup", str(warmup), "--steps", str(steps),
           "--dt", repr(args.dt)]
    if sim_time is not None:
        cmd += ["--sim-time", repr(sim_time)]
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(args.threads)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    elapsed = time.perf_counter() - t0
    with open(log, "a") as f:
        f.write(f"$ OMP_NUM_THREADS={args.threads} {' '.join(cmd)}\n{p.stdout}\n(rc={p.returncode}, {elapsed:.1f} s)\n")
    for line in p.stdout.splitlines():
        if line.startswith("@@RESULT@@ "):
            res = json.loads(line[len("@@RESULT@@ "):])
            # SPlisHSPlasH's own counters, printed at cleanup (whole run, warm-up included)
            m = re.search(r"Total number: DFSPH - iterations: ([0-9.]+)", p.stdout)
            if m:
                res["dfsph_iterations_total"] = float(m.group(1))
            m = re.search(r"Total number: DFSPH - iterationsV: ([0-9.]+)", p.stdout)
            if m:
                res["dfsph_iterationsV_total"] = float(m.group(1))
            return res, elapsed
    sys.stderr.write(p.stdout[-4000:] + "\n")
    raise SystemExit(f"child failed (rc={p.returncode}); full log in {log}")


def pysplishsplash_version():
    try:
        from importlib.metadata import version

        return version("pysplishsplash")
    except Exception:
        return "unknown"


def result_header(args, res):
    """The fields every result line starts with: which simulator, scene and threads."""
    return {
        "peer": "splishsplash",
        "version": pysplishsplash_version(),
        "solver": args.solver.upper(),
        "boundary": args.boundary,
        "n": args.n,
        "particles": res["particles"],
        "threads": args.threads,
        "precision": "f64",
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=17, help="lattice parameter (17 -> 10,404 particles)")
    ap.add_argument("--steps", type=int, default=100, help="timed substeps")
    ap.add_argument("--warmup", type=int, default=20, help="untimed substeps before the timed ones")
    ap.add_argument("--solver", choices=["wcsph", "dfsph"], default="dfsph")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="OMP_NUM_THREADS")
    ap.add_argument("--dt", type=float, default=None, help="fixed substep (default 0.5 ms * 19/(n+2))")
    ap.add_argument("--sim-time", type=float, default=None,
                    help="adaptive steps (SPlisHSPlasH's CFL) over this many simulated seconds")
    ap.add_argument("--cfl", type=float, default=0.5, help="CFL factor with --sim-time")
    ap.add_argument("--dt-min", type=float, default=0.0001, help="smallest step with --sim-time")
    ap.add_argument("--dt-max", type=float, default=0.005, help="largest step with --sim-time")
    ap.add_argument("--boundary", choices=list(BOUNDARY_METHOD), default="bender2019",
                    help="boundary handling (default: Bender 2019 volume maps)")
    ap.add_argument("--map-resolution", type=int, nargs=3, default=[40, 30, 10])
    ap.add_argument("--viscosity", type=float, default=0.01, help="kinematic viscosity m^2/s")
    ap.add_argument("--min-iter", type=int, default=2)
    ap.add_argument("--max-iter", type=int, default=100)
    ap.add_argument("--max-error", type=float, default=0.1, help="DFSPH density error, percent")
    ap.add_argument("--max-error-v", type=float, default=0.1, help="DFSPH divergence error, percent")
    ap.add_argument("--stiffness", type=float, default=50000.0, help="WCSPH stiffness")
    ap.add_argument("--exponent", type=float, default=7.0, help="WCSPH exponent")
    ap.add_argument("--workdir", default=None, help="folder for scene, cache and logs")
    ap.add_argument("--skip-cold", action="store_true", help="skip the cache-building first run")
    # internal
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--scene", help=argparse.SUPPRESS)
    ap.add_argument("--outdir", help=argparse.SUPPRESS)
    args = ap.parse_args()

    _ensure_libgl_preloaded()

    if args.child:
        child(args)
        return

    if args.dt is None:
        args.dt = default_dt(args.n)
    workdir = args.workdir or os.path.join(
        tempfile.gettempdir(), f"noctiluca_splishsplash_n{args.n}_{args.solver}_{args.boundary}")
    os.makedirs(workdir, exist_ok=True)
    tank_obj = os.path.join(workdir, "tank.obj")
    write_tank_obj(tank_obj)
    scene = os.path.join(workdir, "dambreak.json")
    with open(scene, "w") as f:
        json.dump(make_scene(args, tank_obj), f, indent=2)
    outdir = os.path.join(workdir, "output")
    log = os.path.join(workdir, "run.log")
    open(log, "w").close()

    cold = None
    if not args.skip_cold:
        sys.stderr.write(f"[splishsplash] run 1 (init + 1 substep; builds the boundary cache) ... log: {log}\n")
        cold, _ = run_child(args, scene, outdir, 0, 0, log)
        sys.stderr.write(f"[splishsplash] run 1: init + 1 substep {cold['init_plus_run_s']:.1f} s; "
                         f"lattice_matches_reference={cold.get('lattice_matches_reference')}\n")
        if not cold.get("lattice_matches_reference", False):
            sys.stderr.write(f"warning: fluid lattice differs from the reference: {cold}\n")
    if args.sim_time is not None:
        sys.stderr.write(f"[splishsplash] run 2 (timed: adaptive steps over {args.sim_time} s)\n")
        res, _ = run_child(args, scene, outdir, 0, 0, log, sim_time=args.sim_time)
        if "wall_s" not in res:
            raise SystemExit(f"timed run did not complete: {res}; log in {log}")
        sim = res["sim_time_end_s"] - res["sim_time_start_s"]
        out = {
            **result_header(args, res),
            "adaptive": True,
            "cfl": args.cfl,
            "max_error_percent": args.max_error,
            "substeps": res["substeps"],
            "mean_dt": round(res["dt"], 9),
            "wall_s": round(res["wall_s"], 6),
            "sim_time_s": round(sim, 6),
            "wall_s_per_sim_s": round(res["wall_s"] / sim, 4),
            "max_speed": round(res["max_speed"], 4),
            "finite": res["finite"],
            "outside_tank": res["outside_tank"],
        }
        total = res.get("substeps_total", res["substeps"])
        if "dfsph_iterations_total" in res:
            out["mean_pressure_iterations"] = round(res["dfsph_iterations_total"] / total, 2)
        if "dfsph_iterationsV_total" in res:
            out["mean_divergence_iterations"] = round(res["dfsph_iterationsV_total"] / total, 2)
        print(json.dumps(out), flush=True)
        return
    sys.stderr.write(f"[splishsplash] run 2 (timed: {args.warmup} warm-up + {args.steps} substeps)\n")
    res, _ = run_child(args, scene, outdir, args.warmup, args.steps, log)
    if "wall_s" not in res:
        raise SystemExit(f"timed run did not complete: {res}; log in {log}")

    pps = res["particles"] * res["substeps"] / res["wall_s"]
    out = {
        **result_header(args, res),
        "substeps": res["substeps"],
        "dt": round(res["dt"], 9),
        "parallel": args.threads > 1,
        "wall_s": round(res["wall_s"], 6),
        "particle_steps_per_s": round(pps, 1),
        "s_per_substep": round(res["wall_s"] / res["substeps"], 6),
        "init_s_cold": round(cold["init_plus_run_s"], 3) if cold else None,
        "lattice_matches_reference": cold.get("lattice_matches_reference") if cold else None,
        "sim_time_end_s": round(res["sim_time_end_s"], 5),
        "max_speed": round(res["max_speed"], 4),
        "mean_speed": round(res["mean_speed"], 4),
        "finite": res["finite"],
        "outside_tank": res["outside_tank"],
        "min_y": round(res["min_y"], 5),
    }
    total = res.get("substeps_total", args.warmup + args.steps)
    if "dfsph_iterations_total" in res:
        out["mean_pressure_iterations_all_substeps"] = round(res["dfsph_iterations_total"] / total, 2)
    if "dfsph_iterationsV_total" in res:
        out["mean_divergence_iterations_all_substeps"] = round(res["dfsph_iterationsV_total"] / total, 2)
    if abs(res["dt"] - args.dt) > 1e-6 * args.dt + 1e-9:
        sys.stderr.write(f"warning: substep {res['dt']} differs from the requested {args.dt}\n")
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
