"""A geometric LiDAR row follower: the hand-built baseline the learned policy has to beat.

The classical recipe (Higuti et al. 2019; CROW): find the two rows beside the robot in the
middle-channel returns, fit them, take the mid-line, and steer onto it (a PD law with curvature feed-forward, or pure
pursuit).

Each step, batched over environments:
1. points: the raw middle-channel returns within a window ahead, kept only where several rings of
   one azimuth column return at the same range: a stalk is a vertical surface that all four middle
   rings hit, a leaf is a thin blade that one ring hits. (The row map is too coarse for this: with
   0.1 m cells and no returns beside or behind the robot, a row-map variant lost straight rows.)
2. prediction: last step's mid-line, moved into this scan's frame by odometry (the commanded yaw
   rate through the platform's first-order lag), is where the rows are searched;
3. fit: each row is tracked outward through overlapping windows along x (a curved row can swing
   past the robot's centre line within two metres, so no one left/right split holds), each window
   searched around the line extrapolated from the ones before, with Tukey weights; the mid-line
   polynomial is fitted through both rows' window positions. A fit that jumps further than a row
   can move in one control period, or that locked onto a neighbouring corridor, is rejected or
   moved back (unless fits have disagreed with the prediction `max_rejections` scans running: then
   the prediction has drifted, and the fit is taken); an accepted fit corrects the held line by
   `update_gain` of the difference, averaging out the noise of single scans;
4. steering, clipped to omega_max: "pd" takes the mid-line's curvature, heading and offset at a
   preview point (where the robot will be once the platform's first-order lag has caught up) and
   commands omega = v kappa + k_heading heading + k_offset offset; "pursuit" is pure pursuit to the
   mid-line point `lookahead` ahead.

Each row's windows are evidence of the mid-line at the nominal row spacing, so one row seen is
enough; when both are missing the previous estimate is held (moved by odometry) for at most
`hold_time`, then the controller drives straight and reports itself lost (`diagnostics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from croprl.controllers import Controller, Observation


@dataclass
class GeometricConfig:
    # tuned on the training field only (f = 1.8 rad/m, A = 0.20 m, default world): see docs/baseline.md
    row_spacing: float = 0.70  # m, nominal distance between the rows (infers a row that is not seen)
    degree: int = 2  # of the row polynomials
    x_min: float = 0.25  # m, fit window ahead of the sensor
    x_max: float = 2.0  # m
    half_width: float = 0.9  # m, returns further sideways than this from the mid-line are ignored
    vertical_rings: int = 3  # a return counts when this many rings of its column agree on its range
    vertical_tolerance: float = 0.05  # m, how closely they must agree
    window: float = 0.3  # m, length along x of one tracking window
    window_step: float = 0.15  # m, windows overlap by half
    gate: float = 0.15  # m, a return more than this from its row's extrapolated line is not the row
    tukey_scale: float = 0.15  # m, Tukey biweight cut-off of the residuals
    ridge: float = 1e-5  # pulls the mid-line's shape toward the prediction, relative to the returns' weight
    min_points: float = 4.0  # return weight a window needs to count as found
    min_windows: int = 2  # windows a row needs to count as found
    max_jump: float = 0.25  # m, the most the mid-line may move between scans (at x = 0, 0.5, 1 m)
    max_heading: float = 0.7  # rad, the largest believable angle between robot and row
    max_rejections: int = 3  # consecutive rejected fits after which the evidence wins over the prediction
    update_gain: float = 0.5  # of a new fit against the prediction: 1 replaces it, less averages scans' noise
    hold_time: float = 1.0  # s, how long a lost estimate is held before the controller gives up
    law: str = "pd"  # "pd" or "pursuit"
    preview: float = 1.0  # x (lag + control period) of travel: where "pd" reads the mid-line
    k_heading: float = 2.0  # 1/s, "pd" yaw rate per rad of heading error
    k_offset: float = 3.0  # 1/(m s), "pd" yaw rate per m of lateral offset
    lookahead: float = 0.8  # m, "pursuit" distance along x to the target on the mid-line
    gain: float = 1.0  # on the commanded yaw rate (a skid-steer turns less than commanded)

    def __post_init__(self):
        if self.law not in ("pd", "pursuit"):
            raise ValueError(f"GeometricConfig.law must be 'pd' or 'pursuit', got {self.law!r}")
        if self.degree not in (1, 2, 3):
            raise ValueError(f"GeometricConfig.degree must be 1, 2 or 3, got {self.degree}")
        for name in ("row_spacing", "gate", "tukey_scale", "lookahead", "half_width", "gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GeometricConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.x_min < self.x_max:
            raise ValueError(f"GeometricConfig needs x_min < x_max, got {self.x_min}, {self.x_max}")
        if not 0 < self.window_step <= self.window <= self.x_max - self.x_min:
            raise ValueError(
                f"GeometricConfig needs 0 < window_step <= window <= x_max - x_min, got {self.window_step}, "
                f"{self.window}, {self.x_max - self.x_min:g}"
            )
        if not 0 < self.update_gain <= 1:
            raise ValueError(f"GeometricConfig.update_gain must be in (0, 1], got {self.update_gain}")
        if self.max_rejections < 1:
            raise ValueError(f"GeometricConfig.max_rejections must be >= 1, got {self.max_rejections}")
        for name in ("hold_time", "preview", "k_heading", "k_offset", "ridge", "min_points"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"GeometricConfig.{name} must be >= 0, got {getattr(self, name)}")


class GeometricRowFollower(Controller):
    """Batched over environments; `diagnostics` holds the last step's estimates per environment."""

    def __init__(self, cfg: GeometricConfig, world):
        self.cfg = cfg
        self.robot = world.robot.nominal()  # its model of the robot: one robot, not a range
        self.row_map_cfg = world.row_map
        self.rings_per_column = len(world.lidar.rings)
        self.needs_points = True
        self.points_range = cfg.x_max + 1.5  # m: the returns it reads lie within x_max (+ the half width)
        self.num_envs = 0

    # -- state --------------------------------------------------------------------------------

    def reset(self, num_envs: int, device) -> None:
        self.num_envs, self.device = num_envs, torch.device(device)
        z = torch.zeros(num_envs, dtype=torch.float64, device=self.device)
        # the mid-line in the sensor frame: y = coef[0] + coef[1] x + ... + coef[d] x^d
        self.coef = torch.zeros(num_envs, self.cfg.degree + 1, dtype=torch.float64, device=self.device)
        self.omega_cmd = z.clone()  # last command, rad/s
        self.omega_est = z.clone()  # what the platform is doing after its lag (odometry model)
        self.hold_age = z.clone()  # s since a row was last seen
        self.tracking = torch.zeros(num_envs, dtype=torch.bool, device=self.device)  # a line is held
        self.rejections = torch.zeros(num_envs, dtype=torch.long, device=self.device)  # fits rejected in a row
        self.diagnostics: dict[str, torch.Tensor] = {}

    def __call__(self, observation: Observation) -> torch.Tensor:
        if self.num_envs == 0:
            raise RuntimeError("GeometricRowFollower.reset(num_envs, device) must be called before the first step")
        dt = observation.dt
        self._predict(dt)
        found_left, found_right = self._fit(*self._returns(observation))
        seen = found_left | found_right
        self.hold_age = torch.where(seen, torch.zeros_like(self.hold_age), self.hold_age + dt)
        lost = self.hold_age > self.cfg.hold_time
        # lost: forget the held line, so that the next scan is searched from the straight-ahead guess
        self.coef = torch.where(lost[:, None], torch.zeros_like(self.coef), self.coef)
        self.tracking &= ~lost
        omega = self.cfg.gain * (self._pd(dt) if self.cfg.law == "pd" else self._pursuit())
        omega = torch.where(lost, torch.zeros_like(omega), omega).clamp(-self.robot.omega_max, self.robot.omega_max)
        self.omega_cmd = omega
        offset, slope, curvature = self._line_at(torch.zeros_like(omega))
        self.diagnostics = {
            "found_left": found_left,
            "found_right": found_right,
            "hold_age": self.hold_age.clone(),
            "lost": lost,
            "lateral_offset": offset,  # m, where the mid-line is (left of the robot > 0)
            "heading_error": torch.atan(slope),  # rad, the row's direction relative to the robot's
            "curvature": curvature,  # 1/m, of the mid-line at the robot
        }
        return (omega / self.robot.omega_max)[:, None].float()

    # -- phases -------------------------------------------------------------------------------

    def _predict(self, dt: float) -> None:
        """Move last step's mid-line into this step's sensor frame by dead reckoning."""
        lag = self.robot.lag
        self.omega_est += (self.omega_cmd - self.omega_est) * (dt / (lag + dt) if lag > 0 else 1.0)
        dx, dyaw = self.robot.speed * dt, self.omega_est * dt
        stations = torch.linspace(self.cfg.x_min, self.cfg.x_max, 8, dtype=torch.float64, device=self.device)
        xs = stations[None].expand(self.num_envs, -1) + dx  # the old line a little ahead covers the new window
        ys = self._poly(xs)
        c, s = torch.cos(dyaw)[:, None], torch.sin(dyaw)[:, None]
        xn = c * (xs - dx) + s * ys
        yn = -s * (xs - dx) + c * ys
        design = xn[..., None] ** torch.arange(self.cfg.degree + 1, device=self.device)
        self.coef = torch.linalg.lstsq(design, yn[..., None]).solution[..., 0]

    def _returns(self, observation: Observation):
        """The returns to fit, as flat arrays over all environments: (env index, x, y), sensor frame."""
        cfg = self.cfg
        if observation.points is None:
            raise ValueError("GeometricRowFollower needs raw scans (Observation.points)")
        pts = observation.points.to(self.device)
        n, p, _ = pts.shape
        c = self.rings_per_column
        if p % c:
            raise ValueError(f"a scan of {p} points is not whole columns of {c} rings")
        columns = pts.reshape(n, p // c, c, 3)
        x, y, z = columns.unbind(-1)  # (N, M, C)
        near = (x >= cfg.x_min) & (x <= cfg.x_max) & (z >= self.row_map_cfg.z_min) & (z < self.row_map_cfg.z_max)
        env, column = near.any(-1).nonzero(as_tuple=True)  # only columns with a candidate are tested
        keep = near[env, column] & self._vertical(columns[env, column])
        ring_env, ring = keep.nonzero(as_tuple=True)
        env, column = env[ring_env], column[ring_env]
        return env, x[env, column, ring].double(), y[env, column, ring].double()

    def _vertical(self, columns: torch.Tensor) -> torch.Tensor:
        """(K, C) mask of K columns' returns: those with `vertical_rings` rings of their column at about
        the same horizontal range. A scan is column-major (point m * C + c is column m, c-th ring), as
        the VLP-16 reports it."""
        reach = torch.linalg.vector_norm(columns[..., :2], dim=-1)  # (K, C), NaN for misses
        agree = (reach[:, :, None] - reach[:, None, :]).abs() <= self.cfg.vertical_tolerance  # (K, C, C)
        return agree.sum(-1) >= self.cfg.vertical_rings

    def _fit(self, env, x, y):
        """Track both rows outward through windows along x, then fit the mid-line; returns (left, right) found.

        A curved row can swing past the robot's centre line within two metres, so no single split of
        the returns into left and right holds for the whole window: each row is followed from the
        nearest window, where it is unambiguous, outward, each window searched around the line
        extrapolated from the ones before."""
        cfg, half = self.cfg, self.cfg.row_spacing / 2
        starts = torch.arange(cfg.x_min, cfg.x_max - cfg.window / 2 + 1e-9, cfg.window_step, dtype=torch.float64)
        zero = torch.zeros_like(self.coef[:, 0])
        y0, slope0, _ = self._line_at(zero + cfg.x_min + cfg.window / 2)
        station_x, station_y, station_w = [], [], []
        # relative to the predicted mid-line each row stays on its side, however the rows curve
        rel = y - self._poly(x[:, None], env)[:, 0]
        for side in (+1.0, -1.0):
            mine = ((side * rel > -cfg.gate) & (side * rel < cfg.half_width)).nonzero().squeeze(1)
            env_s, x_s, y_s = env[mine], x[mine], y[mine]
            row_y, row_slope = y0 + side * half, slope0.clone()  # the row's line at the current window
            last_x = zero + cfg.x_min + cfg.window / 2
            xs, ys, ws = [], [], []
            for start in starts.tolist():
                centre = start + cfg.window / 2
                predicted = row_y + row_slope * (centre - last_x)
                inside = ((x_s >= start) & (x_s < start + cfg.window)).nonzero().squeeze(1)
                e, xi, yi = env_s[inside], x_s[inside], y_s[inside]
                residual = yi - predicted[e] - row_slope[e] * (xi - centre)
                weight = torch.where(residual.abs() < cfg.gate, _tukey(residual, cfg.tukey_scale), 0.0)
                total = self._segment_sum(e, weight)
                found = total >= cfg.min_points
                safe = total.clamp_min(1e-9)
                # the window's evidence sits where its returns are (their weighted mean), not at its centre
                x_here = torch.where(found, self._segment_sum(e, weight * xi) / safe, centre)
                y_here = predicted + row_slope * (x_here - centre)
                y_here = y_here + torch.where(found, self._segment_sum(e, weight * residual) / safe, 0.0)
                # the slope follows the found windows, smoothed: one stalk per window is a noisy estimate
                gap = x_here - last_x
                measured = (y_here - row_y) / gap.clamp_min(1e-6)
                row_slope = torch.where(found & (gap > 0.05), 0.5 * (row_slope + measured), row_slope)
                # carry the line to the window's centre, where the next prediction starts from
                row_y = torch.where(found, y_here + row_slope * (centre - x_here), row_y)
                last_x = torch.where(found, torch.full_like(last_x, centre), last_x)
                xs.append(x_here)
                ys.append(y_here - side * half)  # this row's evidence of where the mid-line is
                ws.append(torch.where(found, total, 0.0))
            station_x.append(torch.stack(xs, 1))
            station_y.append(torch.stack(ys, 1))
            station_w.append(torch.stack(ws, 1))
        xs, ys, ws = torch.cat(station_x, 1), torch.cat(station_y, 1), torch.cat(station_w, 1)
        found_left = (station_w[0] > 0).sum(1) >= cfg.min_windows
        found_right = (station_w[1] > 0).sum(1) >= cfg.min_windows
        seen = found_left | found_right
        coef = self._fit_midline(xs, ys, ws)
        # The robot is always inside some corridor, and the nearest centre is its own: a fit that
        # locked onto a neighbouring corridor (off by a whole row spacing) is moved back.
        wrapped = torch.remainder(coef[:, 0] + half, cfg.row_spacing) - half
        coef = torch.cat((wrapped[:, None], coef[:, 1:]), dim=1)
        # Validation: in one control period the mid-line cannot jump; a fit that does is a wrong
        # association (stalks of two rows lined up diagonally), so the prediction is kept instead.
        probe = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64, device=self.device)
        powers = probe[:, None] ** torch.arange(cfg.degree + 1, device=self.device)
        jump = ((coef - self.coef) @ powers.T).abs().amax(1)
        # ...unless the evidence has disagreed with the prediction for `max_rejections` scans running:
        # then it is the prediction that is wrong (a drifted heading), and the fit is taken
        trusted = ~self.tracking | (self.rejections >= cfg.max_rejections)
        sane = coef[:, 1].abs() < math.tan(cfg.max_heading)
        plausible = ((jump < cfg.max_jump) | trusted) & sane
        rejected = (found_left | found_right) & sane & ~plausible
        self.rejections = torch.where(rejected, self.rejections + 1, torch.zeros_like(self.rejections))
        found_left, found_right = found_left & plausible, found_right & plausible
        seen = found_left | found_right
        # a held line is corrected toward the new fit, not replaced: one scan's few stalks per window
        # give a noisy heading (0.05-0.1 rad on a straight row), and the lag turns that into weaving
        gain = torch.where(self.tracking, self.cfg.update_gain, 1.0)[:, None]
        self.coef = torch.where(seen[:, None], self.coef + gain * (coef - self.coef), self.coef)
        self.tracking |= seen
        return found_left, found_right

    def _fit_midline(self, xs, ys, ws):
        """Weighted least squares of the mid-line polynomial through the windows' evidence, ridge-pulled
        toward the prediction so that a few windows cannot bend it arbitrarily."""
        d = self.cfg.degree
        design = xs[..., None] ** torch.arange(d + 1, device=self.device)  # (N, S, d+1)
        w = ws[..., None]
        normal = (design * w).transpose(1, 2) @ design
        rhs = ((design * w) * ys[..., None]).sum(1)
        strength = torch.full((d + 1,), self.cfg.ridge, dtype=torch.float64, device=self.device)
        strength[0] = 1e-6
        scale = ws.sum(1).clamp_min(1.0)[:, None] * strength
        return torch.linalg.solve(normal + torch.diag_embed(scale), rhs + scale * self.coef)

    def _segment_sum(self, env: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
        return torch.zeros(self.num_envs, dtype=torch.float64, device=self.device).index_add_(0, env, values)

    def _poly(self, x: torch.Tensor, env: torch.Tensor | None = None) -> torch.Tensor:
        """The mid-line's y at stations x (N, S), or at (M, S) for the environments `env` (M,)."""
        powers = x[..., None] ** torch.arange(self.cfg.degree + 1, device=self.device)
        coef = self.coef if env is None else self.coef[env]
        return (powers * coef[:, None]).sum(-1)

    def _line_at(self, x: torch.Tensor):
        """(offset, slope, curvature) of the mid-line at x (N,): y, dy/dx and kappa."""
        d = self.cfg.degree
        p = torch.arange(d + 1, device=self.device, dtype=torch.float64)
        xp = x[:, None] ** p  # x^0 .. x^d
        y = (self.coef * xp).sum(1)
        dy = (self.coef[:, 1:] * p[1:] * xp[:, :-1]).sum(1)
        ddy = (self.coef[:, 2:] * (p[2:] * (p[2:] - 1)) * xp[:, :-2]).sum(1) if d >= 2 else torch.zeros_like(y)
        return y, dy, ddy / (1 + dy**2) ** 1.5

    def _pd(self, dt: float) -> torch.Tensor:
        """omega = v kappa + k_heading heading + k_offset offset, all read at the preview point."""
        cfg, v = self.cfg, self.robot.speed
        x_p = torch.full((self.num_envs,), cfg.preview * (self.robot.lag + dt) * v, dtype=torch.float64)
        offset, slope, curvature = self._line_at(x_p.to(self.device))
        return v * curvature + cfg.k_heading * torch.atan(slope) + cfg.k_offset * offset

    def _pursuit(self) -> torch.Tensor:
        """Pure pursuit to the mid-line point ahead: omega = 2 v y_t / (x_t^2 + y_t^2)."""
        v = self.robot.speed
        x_t = torch.full((self.num_envs,), self.cfg.lookahead, dtype=torch.float64, device=self.device)
        y_t = self._line_at(x_t)[0]
        return 2 * v * y_t / (x_t**2 + y_t**2)


def _tukey(residual: torch.Tensor, scale: float) -> torch.Tensor:
    u = (residual / scale).clamp(-1.0, 1.0)
    return (1 - u**2) ** 2
