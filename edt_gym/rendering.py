"""pygame rendering of the EDT environments (imported lazily by ``render``).

Left: Earth, the osculating orbit of the centre of mass and the system on it.
Right: a close-up of the tethers around the mother satellite, in the local
frame (radial up), with the tether length drawn exaggerated so the libration
is visible; in "track" the reference tethers are drawn as blue lines.
Bottom: the two currents as signed bars (red positive, blue negative) on a scale of
+-max_current, and the time.  Top right: the key (:data:`KEY_RECT`) to the markers, lines and bars.
"""

from __future__ import annotations

import math

import numpy as np

from edt_gym.physics import layout
from edt_gym.physics.model import EDTModel

__all__ = ["HEIGHT", "KEY_RECT", "WIDTH", "Renderer"]

WIDTH, HEIGHT = 720, 420  # px
KEY_RECT = (330, 2, 388, 66)  # px: left, top, width, height of the key (top right, above the close-up)
_BACKGROUND = (255, 255, 255)
_TEXT = (0, 0, 0)
_GREY_TEXT = (90, 90, 90)
_EARTH = (70, 120, 200)
_ORBIT = (150, 150, 150)
_CENTRE = (200, 30, 30)  # the centre of mass C on its orbit
_TETHER = (40, 40, 40)
_REF = (110, 140, 230)
_SATS = ((90, 90, 90), (220, 120, 20), (30, 150, 60))  # mother satellite, subsatellite 1, subsatellite 2
_SAT_RADII = (8, 5, 5)  # px
_POSITIVE, _NEGATIVE = (210, 50, 50), (50, 80, 210)  # current bars
_BAR_TRACK = (230, 230, 230)
_ORBIT_PERIOD = 7457.5  # s, the paper's orbit (for the time in orbits)
_ROLL = (150, 40, 150)  # the tethers in the roll view (out_of_plane)
_ROLL_BOUND = math.pi / 3.0  # rad, edt_gym.transition.ROLL_TUMBLE_ANGLE (marked in the roll view)
ROLL_VIEW_ORIGIN = (668, 96)  # px: the mother satellite in the roll view (right edge, beside the close-up)


class Renderer:
    """Draws a state onto a pygame surface; a window for "human", an array for "rgb_array"."""

    def __init__(self, render_mode: str, fps: int) -> None:
        try:
            import pygame
        except ImportError as e:  # pragma: no cover - pygame is a dependency
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled("pygame is not installed, run `pip install pygame`") from e
        self._pg = pygame
        self.render_mode = render_mode
        self.fps = fps
        pygame.font.init()
        if render_mode == "human":
            pygame.display.init()
            self.screen = pygame.display.set_mode((WIDTH, HEIGHT))
            pygame.display.set_caption("EDTDoublePendulum-v0")
        else:
            self.screen = pygame.Surface((WIDTH, HEIGHT))
        self.clock = pygame.time.Clock()
        self.font = pygame.font.Font(None, 20)
        self.small = pygame.font.Font(None, 17)

    def draw(
        self,
        model: EDTModel,
        x: np.ndarray,
        currents: np.ndarray,
        max_current: float,
        t: float,
        xm: np.ndarray | None,
        rolls: tuple[float, float] | None = None,
    ) -> np.ndarray | None:
        """Draw state ``x`` (8,: the planar state, or the 3-D state's in-plane part), the currents (A), the time
        (s) and the reference ``xm`` (4,) or None; ``rolls`` (phi1, phi2) rad (out_of_plane) adds the roll view."""
        pg = self._pg
        s = self.screen
        s.fill(_BACKGROUND)
        p = model.params

        # --- orbit view (left half), 1 px = scale m
        cx, cy, half = 210, 200, 190
        mu = p.mu
        rc, eta, drc, deta = x[layout.RC], x[layout.ETA], x[layout.DRC], x[layout.DETA]
        h = rc * rc * deta
        semi_latus = h * h / mu
        ec, es = semi_latus / rc - 1.0, drc * h / mu
        ecc = math.hypot(ec, es)
        omega = eta - math.atan2(es, ec)
        apo = semi_latus / max(1.0 - ecc, 1e-3)
        scale = min(apo, 3.0 * rc) * 1.05 / half
        pg.draw.circle(s, _EARTH, (cx, cy), max(2, int(p.earth_radius / scale)))
        pts = []
        for k in range(181):
            nu = 2.0 * math.pi * k / 180
            r = semi_latus / (1.0 + ecc * math.cos(nu))
            if r <= 0 or r > 3.0 * rc:
                continue
            pts.append((cx + r * math.cos(nu + omega) / scale, cy - r * math.sin(nu + omega) / scale))
        if len(pts) > 2:
            pg.draw.lines(s, _ORBIT, ecc < 1.0, pts, 1)
        c = (cx + rc * math.cos(eta) / scale, cy - rc * math.sin(eta) / scale)
        pg.draw.circle(s, _CENTRE, (int(c[0]), int(c[1])), 4)

        # --- close-up (right half): local frame, radial up, tether lengths exaggerated
        ox, oy, length = 540, 90, 110.0  # px per tether
        ltot = p.l1 + p.l2

        def local_points(th1: float, th2: float) -> list[tuple[float, float]]:
            # local x (radial) up on screen, local y (along-track) to the left, so z (orbit normal)
            # points out of the screen as in the orbit view
            pts_local = [(0.0, 0.0)]
            for ang, lk in ((th1, p.l1), (th1 + th2, p.l2)):
                lx, ly = pts_local[-1]
                frac = 2.0 * lk / ltot
                pts_local.append((lx + frac * math.cos(ang), ly + frac * math.sin(ang)))
            return [(ox - length * py, oy - length * px) for px, py in pts_local]

        if xm is not None:
            pg.draw.lines(s, _REF, False, local_points(xm[layout.THETAM1], xm[layout.THETAM2]), 2)
        sat = local_points(x[layout.THETA1], x[layout.THETA2])
        pg.draw.lines(s, _TETHER, False, sat, 2)
        for pt, colour, radius in zip(sat, _SATS, _SAT_RADII, strict=False):
            pg.draw.circle(s, colour, (int(pt[0]), int(pt[1])), radius)
        pg.draw.line(s, (220, 220, 220), (ox, oy + 10), (ox, oy + 2.1 * length), 1)
        s.blit(self.font.render("<- along-track", True, _GREY_TEXT), (ox - 150, oy - 5))
        s.blit(self.font.render("local vertical (Earth below), tethers not to scale", True, _GREY_TEXT), (400, 395))

        if rolls is not None:
            self._draw_rolls(x[layout.THETA1], x[layout.THETA2], rolls)

        # --- currents: signed bars on a scale of +-max_current
        bx, bw = 470, 100
        for k, (label, y) in enumerate((("I1", 318), ("I2", 342))):
            frac = float(np.clip(currents[k] / max_current, -1.0, 1.0))
            pg.draw.rect(s, _BAR_TRACK, (bx - bw, y, 2 * bw, 14))
            colour = _POSITIVE if frac >= 0 else _NEGATIVE
            x0 = bx if frac >= 0 else bx + frac * bw
            pg.draw.rect(s, colour, (x0, y, abs(frac) * bw, 14))
            s.blit(self.font.render(f"{label} = {currents[k]:+6.2f} A", True, _TEXT), (bx + bw + 8, y))
        for frac in (-1.0, 0.0, 1.0):  # scale: ticks and labels at -max, 0, +max
            tx = bx + frac * bw
            pg.draw.line(s, _GREY_TEXT, (tx, 314), (tx, 362), 1)
            text = self.small.render("0" if frac == 0 else f"{frac * max_current:+g} A", True, _GREY_TEXT)
            s.blit(text, (tx - text.get_width() / 2, 365))
        s.blit(self.font.render(f"t = {t:.0f} s = {t / _ORBIT_PERIOD:.2f} orbits", True, _TEXT), (10, 395))

        self._draw_key(xm is not None, max_current)

        if self.render_mode == "human":
            pg.event.pump()
            self.clock.tick(self.fps)
            pg.display.flip()
            return None
        return np.transpose(np.array(pg.surfarray.pixels3d(s)), axes=(1, 0, 2))

    def _draw_rolls(self, th1: float, th2: float, rolls: tuple[float, float]) -> None:
        """The roll view (out_of_plane): the tethers seen along the track, radial up, the orbit normal to the
        right (tether lengths exaggerated as in the close-up), the roll bound pi/3 in light red, the rolls in text."""
        pg, s = self._pg, self.screen
        ox, oy, length = ROLL_VIEW_ORIGIN[0], ROLL_VIEW_ORIGIN[1], 80.0  # px per tether
        for sign in (-1.0, 1.0):  # the tumbling bound |phi| = pi/3 of a radial tether
            end = (ox + sign * 1.2 * length * math.sin(_ROLL_BOUND), oy + 1.2 * length * math.cos(_ROLL_BOUND))
            pg.draw.line(s, (225, 200, 200), (ox, oy), end, 1)
        pg.draw.line(s, (220, 220, 220), (ox, oy + 10), (ox, oy + 2.1 * length), 1)
        pts = [(float(ox), float(oy))]
        for ang, phi in ((th1, rolls[0]), (th1 + th2, rolls[1])):
            radial, normal = math.cos(phi) * math.cos(ang), math.sin(phi)
            pts.append((pts[-1][0] + length * normal, pts[-1][1] - length * radial))
        pg.draw.lines(s, _ROLL, False, pts, 2)
        for pt, colour, radius in zip(pts, _SATS, _SAT_RADII, strict=False):
            pg.draw.circle(s, colour, (int(pt[0]), int(pt[1])), radius)
        s.blit(self.small.render("roll view, normal ->", True, _GREY_TEXT), (ox - 75, oy - 22))
        for k, phi in enumerate(rolls):
            s.blit(self.small.render(f"phi{k + 1} = {phi:+.3f} rad", True, _TEXT), (ox - 40, oy + 176 + 14 * k))

    def _draw_key(self, tracking: bool, max_current: float) -> None:
        """The key, in :data:`KEY_RECT` on a white box (drawn last, so over a tether swung up into it)."""
        pg, s, font = self._pg, self.screen, self.small
        left, top = KEY_RECT[:2]
        pg.draw.rect(s, _BACKGROUND, KEY_RECT)
        pg.draw.rect(s, (200, 200, 200), KEY_RECT, 1)
        col = (left + 8, left + 135, left + 262)  # three columns
        row = (top + 11, top + 32, top + 53)  # centres of three rows

        def marker(x: float, y: float, colour: tuple[int, int, int], radius: int, label: str) -> None:
            pg.draw.circle(s, colour, (int(x + 6), int(y)), radius)
            s.blit(font.render(label, True, _TEXT), (x + 16, y - 6))

        def line(x: float, y: float, colour: tuple[int, int, int], label: str) -> None:
            pg.draw.line(s, colour, (x, y), (x + 14, y), 2)
            s.blit(font.render(label, True, _TEXT), (x + 19, y - 6))

        for x, colour, radius, label in zip(
            col, _SATS, _SAT_RADII, ("mother satellite", "subsatellite 1", "subsatellite 2"), strict=True
        ):
            marker(x, row[0], colour, radius, label)
        line(col[0], row[1], _TETHER, "tethers")
        if tracking:
            line(col[1], row[1], _REF, "reference tethers")
        marker(col[2], row[1], _CENTRE, 4, "C on its orbit")
        for x, colour, label in ((col[0], _POSITIVE, "current I > 0"), (col[1], _NEGATIVE, "current I < 0")):
            pg.draw.rect(s, colour, (x, row[2] - 5, 14, 10))
            s.blit(font.render(label, True, _TEXT), (x + 19, row[2] - 6))
        s.blit(font.render(f"full bar: ±{max_current:g} A", True, _TEXT), (col[2], row[2] - 6))

    def close(self) -> None:
        if self.render_mode == "human":
            self._pg.display.quit()
