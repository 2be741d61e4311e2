"""Exports of a `FlightPlan`: CSV setpoints, Crazyflie polynomial trajectories, QGroundControl missions, a 3-D PNG.

- CSV: one setpoint per row, `t,x,y,z,r,g,b` (the plan's own 100 Hz samples).
- Crazyflie: the pieces cflib's trajectory memory takes (`Poly4D`: a duration and 8 coefficients per axis
  x, y, z, yaw, lowest power first, time from the start of the piece): 7th-order pieces, each as long as a
  least-squares fit allows, with position, velocity and acceleration matched at every knot (the flown path
  is C2), plus the LED switch times the high-level commander cannot carry.
- QGroundControl `.plan`: take-off, waypoints (the path thinned to a tolerance), the LED as DO_SET_RELAY or
  DO_SET_SERVO commands, landing; local metres turned into latitude/longitude around a home position
  (x east, y north, z up relative to home, as in the world frame with the camera facing north).
"""
from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from .errors import InputError
from .fileio import atomic_write_bytes, atomic_write_text
from .plan import FlightPlan

POLY_DEGREE = 7
#: PX4 SITL's default home (latitude, longitude, altitude AMSL in metres).
DEFAULT_HOME = (47.397742, 8.545594, 488.0)
EARTH_RADIUS_M = 6378137.0
MAV_CMD = {"waypoint": 16, "land": 21, "takeoff": 22, "change_speed": 178, "relay": 181, "servo": 183}
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3


# --- CSV --------------------------------------------------------------------------------------------

def to_csv(plan: FlightPlan) -> str:
    """The plan as CSV setpoints: a header `t,x,y,z,r,g,b`, then one row per sample."""
    rows = ["t,x,y,z,r,g,b"]
    for t, p, c in zip(plan.t, plan.xyz, plan.rgb):
        rows.append(f"{t:.4f},{p[0]:.5f},{p[1]:.5f},{p[2]:.5f},{c[0]:.4g},{c[1]:.4g},{c[2]:.4g}")
    return "\n".join(rows) + "\n"


def save_csv(plan: FlightPlan, path) -> Path:
    """Write `to_csv(plan)` atomically."""
    return atomic_write_text(path, to_csv(plan))


# --- Crazyflie polynomial trajectories ------------------------------------------------------------------

def _derivatives(plan: FlightPlan) -> np.ndarray:
    """(4, M, 3): position, velocity, acceleration and jerk at every sample, from local quintic fits."""
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(plan.t)))
    win = min(11, len(plan.t) - (1 - len(plan.t) % 2))
    if win < 7:
        d1 = np.gradient(plan.xyz, plan.t, axis=0)
        d2 = np.gradient(d1, plan.t, axis=0)
        return np.stack([plan.xyz, d1, d2, np.gradient(d2, plan.t, axis=0)])
    out = [plan.xyz]
    for k in (1, 2, 3):
        out.append(savgol_filter(plan.xyz, win, 5, deriv=k, delta=dt, axis=0, mode="interp"))
    d = np.stack(out)
    rest = np.linalg.norm(d[1], axis=1) < 1e-3  # at rest the plan is exactly still
    d[1:, rest] = 0.0
    return d


def _hermite7(T: float, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Coefficients (8, 3), lowest power first, of the 7th-order polynomial on [0, T] whose position, velocity,
    acceleration and jerk are `a` (4,3) at 0 and `b` (4,3) at T."""
    c = np.zeros((8, a.shape[1]))
    c[0], c[1], c[2], c[3] = a[0], a[1], a[2] / 2, a[3] / 6
    rows = []
    for k in range(4):  # k-th derivative of t^n at T, n = 4..7
        rows.append([math.factorial(n) / math.factorial(n - k) * T ** (n - k) for n in range(4, 8)])
    A = np.array(rows)
    low = np.zeros((4, a.shape[1]))
    for k in range(4):
        low[k] = sum(math.factorial(n) / math.factorial(n - k) * T ** (n - k) * c[n] for n in range(k, 4))
    c[4:] = np.linalg.solve(A, b - low)
    return c


def _fit7(T: float, tau: np.ndarray, x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Coefficients (8, 3), lowest power first, of the 7th-order polynomial on [0, T] with position, velocity
    and acceleration `a` (3,3) at 0 and `b` (3,3) at T that is closest (least squares) to samples `x` at `tau`."""
    def rows(tt, k):
        return np.array([[math.factorial(n) / math.factorial(n - k) * tt ** (n - k) if n >= k else 0.0
                          for n in range(8)]])
    C = np.vstack([rows(0.0, k) for k in range(3)] + [rows(T, k) for k in range(3)])
    f = np.vstack([a, b])
    M = np.vander(tau, 8, increasing=True)
    # KKT system of min |M c - x|^2 subject to C c = f
    K = np.block([[2 * M.T @ M, C.T], [C, np.zeros((6, 6))]])
    rhs = np.vstack([2 * M.T @ x, f])
    sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    return sol[:8]


def polyval(coeffs, t, deriv: int = 0):
    """Evaluate a lowest-power-first polynomial (or its `deriv`-th derivative) at times `t`."""
    c = np.polynomial.polynomial.polyder(np.asarray(coeffs, float), deriv) if deriv else np.asarray(coeffs, float)
    return np.polynomial.polynomial.polyval(np.asarray(t, float), c)


def crazyflie_pieces(plan: FlightPlan, tol_m: float = 0.002, max_piece_s: float = 2.0) -> list[tuple]:
    """The plan as Crazyflie `Poly4D` pieces: [(duration, cx[8], cy[8], cz[8], cyaw[8])], in flight order.

    Knots sit at the plan's rest points (stroke ends, corners, where the LED switches) and wherever a piece would
    stray more than `tol_m` from the plan's samples or its acceleration by 3% of a_max (the planner keeps a
    2% margin below a_max for this); yaw stays 0.
    """
    d = _derivatives(plan)
    t = plan.t
    speed = np.linalg.norm(d[1], axis=1)
    still = speed < 1e-3
    # knots: the first and last samples of every stillness run, and the ends of the plan
    change = np.diff(still.astype(int))
    stops, starts = np.nonzero(change > 0)[0] + 1, np.nonzero(change < 0)[0]  # first and last still samples
    knots = sorted(set([0, len(t) - 1, *stops.tolist(), *starts.tolist()]))  # the LED switches at rest, too
    a_tol = 0.03 * plan.limits["a_max"]

    def fit(i, j):
        T = float(t[j] - t[i])
        tau = t[i:j + 1] - t[i]
        c = _fit7(T, tau, plan.xyz[i:j + 1], d[:3, i], d[:3, j])
        ok = (np.linalg.norm(polyval_cols(c, tau) - plan.xyz[i:j + 1], axis=1).max() <= tol_m
              and np.linalg.norm(polyval_cols(c, tau, 2) - d[2, i:j + 1], axis=1).max() <= a_tol and T <= max_piece_s)
        return ok, T, c

    pieces = []
    for a, b in zip(knots, knots[1:]):
        if b <= a:
            continue
        if still[a:b + 1].all():  # a hold: one constant piece
            c = np.zeros((8, 3))
            c[0] = plan.xyz[a]
            pieces.append((float(t[b] - t[a]), c))
            continue
        i = a
        while i < b:  # the longest piece from i that fits, by bisection on its end
            ok, T, c = fit(i, b)
            if not ok:
                lo, hi, best = i + 1, b - 1, None
                while lo <= hi:
                    m = (lo + hi) // 2
                    ok_m, T_m, c_m = fit(i, m)
                    if ok_m:
                        best, lo = (m, T_m, c_m), m + 1
                    else:
                        hi = m - 1
                m, T, c = best if best else (min(i + 4, b), *fit(i, min(i + 4, b))[1:])
            else:
                m = b
            pieces.append((T, c))
            i = m
    return [(T, c[:, 0].tolist(), c[:, 1].tolist(), c[:, 2].tolist(), [0.0] * 8) for T, c in pieces]


def polyval_cols(c: np.ndarray, tau: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Evaluate (8, K) lowest-power-first coefficient columns at times `tau`: (len(tau), K)."""
    return np.column_stack([polyval(c[:, k], tau, deriv) for k in range(c.shape[1])])


def sample_pieces(pieces, rate_hz: float = 1000.0, deriv: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Times and (N,3) values (position or a derivative) of Crazyflie pieces, as the Crazyflie flies them."""
    ts, vs, t0 = [], [], 0.0
    for T, cx, cy, cz, _ in pieces:
        tau = np.arange(0, T, 1.0 / rate_hz)
        c = np.column_stack([cx, cy, cz])
        ts.append(t0 + tau)
        vs.append(polyval_cols(c, tau, deriv))
        t0 += T
    return np.concatenate(ts), np.vstack(vs)


#: Poly4D pieces that fit the Crazyflie's 4 KiB trajectory memory (132 bytes each: 33 floats).
CRAZYFLIE_MEMORY_PIECES = 4096 // 132


def memory_batches(pieces: list, capacity: int = CRAZYFLIE_MEMORY_PIECES) -> list[list]:
    """Split pieces into consecutive batches that each fit the trajectory memory, cutting where the drone is at
    rest when it can (the next batch is uploaded and started there); a stroke longer than a whole memory is
    cut between two pieces, where position, velocity, acceleration and jerk still match."""
    def at_rest(p):
        return float(np.linalg.norm([polyval(c, p[0], 1) for c in p[1:4]])) < 1e-3

    batches, cur = [], []
    for piece in pieces:
        cur.append(piece)
        if len(cur) == capacity:
            cut = max((i for i, p in enumerate(cur) if at_rest(p) and i >= capacity // 3), default=len(cur) - 1)
            batches.append(cur[:cut + 1])
            cur = cur[cut + 1:]
    if cur:
        batches.append(cur)
    return batches


def led_events(plan: FlightPlan) -> list[tuple[float, tuple]]:
    """The LED's switch times: [(t, (r, g, b))], the first at the plan's start, one per colour change."""
    out = [(float(plan.t[0]), tuple(float(v) for v in plan.rgb[0]))]
    for i in np.nonzero(np.any(np.diff(plan.rgb, axis=0) != 0, axis=1))[0] + 1:
        out.append((float(plan.t[i]), tuple(float(v) for v in plan.rgb[i])))
    return out


def crazyflie_json(plan: FlightPlan) -> dict:
    """What `dronelight plan --format crazyflie` writes: the pieces, the LED events and where the plan starts."""
    pieces = crazyflie_pieces(plan)
    return {"format": "crazyflie-poly4d", "text": plan.text, "limits": plan.limits,
            "start": plan.xyz[0].tolist(), "duration_s": float(sum(p[0] for p in pieces)),
            "pieces": [{"duration": T, "x": cx, "y": cy, "z": cz, "yaw": cyaw} for T, cx, cy, cz, cyaw in pieces],
            "led_events": [{"t": t, "rgb": list(c)} for t, c in led_events(plan)]}


def load_crazyflie(path) -> tuple[list[tuple], list[tuple]]:
    """Read a `--format crazyflie` file back: (pieces, led_events), or raise `InputError` naming the file."""
    from .fileio import read_json

    d = read_json(path, "Crazyflie trajectory")
    try:
        pieces = [(float(p["duration"]), *(list(map(float, p[k])) for k in ("x", "y", "z", "yaw")))
                  for p in d["pieces"]]
        events = [(float(e["t"]), tuple(map(float, e["rgb"]))) for e in d["led_events"]]
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{path}: not a Crazyflie trajectory (pieces with duration, x, y, z, yaw; led_events)") from None
    if any(len(p[k]) != 8 for p in pieces for k in (1, 2, 3, 4)) or any(p[0] <= 0 for p in pieces):
        raise InputError(f"{path}: every piece needs a positive duration and 8 coefficients per axis")
    return pieces, events


# --- QGroundControl mission ------------------------------------------------------------------------------

def _thin(p: np.ndarray, tol: float) -> list[int]:
    """Indices of a Douglas-Peucker thinning of polyline `p` (N,3) to `tol` metres; both ends kept."""
    keep = np.zeros(len(p), bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(p) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = p[i], p[j]
        ab = b - a
        L = np.linalg.norm(ab)
        q = p[i + 1:j] - a
        dist = (np.linalg.norm(np.cross(q, ab), axis=1) / L) if L > 1e-9 else np.linalg.norm(q, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tol:
            keep[i + 1 + k] = True
            stack.extend([(i, i + 1 + k), (i + 1 + k, j)])
    return np.nonzero(keep)[0].tolist()


def local_to_global(xyz, home=DEFAULT_HOME) -> np.ndarray:
    """Local metres (x east, y north, z up from home) to (lat, lon, alt relative to home), equirectangular."""
    xyz = np.atleast_2d(np.asarray(xyz, float))
    lat0, lon0 = home[0], home[1]
    lat = lat0 + np.degrees(xyz[:, 1] / EARTH_RADIUS_M)
    lon = lon0 + np.degrees(xyz[:, 0] / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return np.column_stack([lat, lon, xyz[:, 2]])


def parse_led(spec: str) -> tuple:
    """'relay:N' or 'servo:N[:OFF_PWM:ON_PWM]' -> ('relay', N) or ('servo', N, off, on)."""
    parts = spec.split(":")
    try:
        if parts[0] == "relay" and len(parts) == 2:
            return ("relay", int(parts[1]))
        if parts[0] == "servo" and len(parts) in (2, 4):
            off, on = (int(parts[2]), int(parts[3])) if len(parts) == 4 else (1000, 2000)
            return ("servo", int(parts[1]), off, on)
    except ValueError:
        pass
    raise InputError(f"LED output {spec!r}: use relay:N or servo:N[:OFF_PWM:ON_PWM]")


def qgc_plan(plan: FlightPlan, home=DEFAULT_HOME, led="relay:0", tol_m: float = 0.02) -> dict:
    """The plan as a QGroundControl mission (`.plan` JSON): take-off, waypoints, LED commands, landing."""
    led = parse_led(led) if isinstance(led, str) else tuple(led)
    if not (-90 <= home[0] <= 90 and -180 <= home[1] <= 180):
        raise InputError(f"home {home!r} is not a latitude, longitude, altitude")
    items, seq = [], [0]

    def item(cmd, params, alt=None):
        seq[0] += 1
        it = {"type": "SimpleItem", "autoContinue": True, "command": MAV_CMD[cmd], "doJumpId": seq[0],
              "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT if alt is not None else 2, "params": params}
        if alt is not None:
            it.update({"Altitude": alt, "AltitudeMode": 1, "AMSLAltAboveTerrain": None})
        items.append(it)

    def led_item(on):
        if led[0] == "relay":
            item("relay", [led[1], 1 if on else 0, 0, 0, 0, 0, 0])
        else:
            item("servo", [led[1], led[3] if on else led[2], 0, 0, 0, 0, 0])

    g = local_to_global(plan.xyz, home)
    item("takeoff", [0, 0, 0, None, g[0, 0], g[0, 1], g[0, 2]], alt=float(g[0, 2]))
    item("change_speed", [1, plan.limits["v_max"], -1, 0, 0, 0, 0])
    on = plan.led_on
    runs = np.split(np.arange(len(on)), np.nonzero(np.diff(on.astype(int)))[0] + 1)
    for run in runs:
        lit = bool(on[run[0]])
        led_item(lit)
        idx = run[_thin(plan.xyz[run], tol_m)] if len(run) > 1 else run
        for i in idx:
            item("waypoint", [0, 0.05, 0, None, float(g[i, 0]), float(g[i, 1]), float(g[i, 2])],
                 alt=float(g[i, 2]))
    led_item(False)
    item("land", [0, 0, 0, None, float(g[-1, 0]), float(g[-1, 1]), 0], alt=0.0)
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"cruiseSpeed": plan.limits["v_max"], "hoverSpeed": plan.limits["v_max"],
                        "firmwareType": 12, "vehicleType": 2, "version": 2,
                        "plannedHomePosition": [home[0], home[1], home[2]], "items": items}}


# --- PNG ----------------------------------------------------------------------------------------------

def plot_png(plan: FlightPlan, path, log=None, title: str | None = None) -> Path:
    """A 3-D picture of the plan (LED on in its colour, pen-up dashed grey) and, if given, the flown path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(7, 6), dpi=100)
    ax = fig.add_subplot(projection="3d")
    on = plan.led_on
    runs = np.split(np.arange(len(on)), np.nonzero(np.diff(on.astype(int)))[0] + 1)
    for run in runs:
        p = plan.xyz[run[0]:run[-1] + 2]
        if on[run[0]]:
            rgb = plan.rgb[run[0]]
            ink = "k" if rgb.min() > 0.7 else tuple(np.clip(rgb * 0.85, 0, 1))  # white light drawn black on white
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=ink, lw=2.5, alpha=0.8)
        else:
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color="0.6", lw=0.8, ls="--")
    if log is not None:
        ax.plot(log.xyz[:, 0], log.xyz[:, 1], log.xyz[:, 2], color="tab:red", lw=0.7, alpha=0.8,
                label=f"flown ({log.backend})")
        ax.legend(loc="upper left")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    pts = plan.xyz if log is None else np.vstack([plan.xyz, log.xyz])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.1)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.view_init(elev=12, azim=-90)  # as the camera sees it: from -y, looking along +y
    ax.set_title(title or f"{plan.text!r}: {plan.duration_s:.1f} s")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def save(plan: FlightPlan, path, fmt: str = "json", **kw) -> Path:
    """Write a plan in one of the formats `json`, `csv`, `crazyflie`, `qgc` (keywords go to `qgc_plan`)."""
    if fmt == "json":
        return plan.save(path)
    if fmt == "csv":
        return save_csv(plan, path)
    if fmt == "crazyflie":
        return atomic_write_text(path, json.dumps(crazyflie_json(plan)))
    if fmt == "qgc":
        return atomic_write_text(path, json.dumps(qgc_plan(plan, **kw), indent=1))
    raise InputError(f"unknown plan format {fmt!r}: use json, csv, crazyflie or qgc")
