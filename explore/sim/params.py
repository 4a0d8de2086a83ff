"""Simulation parameters: the ``houseexpo`` preset and the cell quantities derived from it."""

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SimParams:
    """Every number of the simulator, in metres and degrees; defaults are the ``houseexpo`` preset.

    The preset follows PseudoSLAM's exploration benchmark: 16 cells per metre, robot radius
    0.2 m, forward 1.0 m, turns of 30 degrees, a 2 m laser with a 180 degree field of view at
    one beam per degree, no noise, a 4 m local crop rendered at 64x64.

    Headings are discrete: the robot starts at a multiple of ``turn_deg`` and turns by it, so
    ``360 / turn_deg`` must be a whole number. The laser is cast in sectors of ``turn_deg``
    degrees, so ``fov_deg`` must be a whole number of turns and every sector must hold a whole
    number of beams.

    ``coverage_threshold``: an episode terminates when coverage reaches it; ``None`` never
    terminates (evaluations that run every episode for the full budget).
    """

    cells_per_m: float = 16.0
    robot_radius_m: float = 0.2
    forward_m: float = 1.0
    turn_deg: float = 30.0
    laser_range_m: float = 2.0
    fov_deg: float = 180.0
    num_beams: int = 180
    crop_m: float = 4.0
    crop_cells: int = 64
    coverage_threshold: float | None = 0.95

    def __post_init__(self) -> None:
        positive = ("cells_per_m", "robot_radius_m", "forward_m", "turn_deg", "laser_range_m")
        for name in positive + ("fov_deg", "crop_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SimParams.{name} must be > 0, got {getattr(self, name)}")
        if not _is_whole(360.0 / self.turn_deg):
            raise ValueError(f"SimParams.turn_deg={self.turn_deg} must divide 360 degrees")
        if self.fov_deg > 360 or not _is_whole(self.fov_deg / self.turn_deg):
            raise ValueError(
                f"SimParams.fov_deg={self.fov_deg} must be <= 360 and a whole number of "
                f"turn_deg={self.turn_deg} sectors"
            )
        if self.num_beams < 1 or not _is_whole(self.num_beams * self.turn_deg / self.fov_deg):
            raise ValueError(
                f"SimParams.num_beams={self.num_beams} must put a whole number of beams in each "
                f"{self.turn_deg} degree sector of the {self.fov_deg} degree field of view"
            )
        if self.crop_cells < 2 or self.crop_cells % 2:
            raise ValueError(f"SimParams.crop_cells must be even and >= 2, got {self.crop_cells}")
        if self.coverage_threshold is not None and not 0 < self.coverage_threshold <= 1:
            raise ValueError(
                f"SimParams.coverage_threshold must be in (0, 1], got {self.coverage_threshold}"
            )

    @property
    def cell_size_m(self) -> float:
        return 1.0 / self.cells_per_m

    @property
    def cell_area_m2(self) -> float:
        return self.cell_size_m**2

    @property
    def robot_radius_cells(self) -> float:
        return self.robot_radius_m * self.cells_per_m

    @property
    def forward_cells(self) -> float:
        return self.forward_m * self.cells_per_m

    @property
    def laser_range_cells(self) -> float:
        return self.laser_range_m * self.cells_per_m

    @property
    def num_headings(self) -> int:
        return round(360.0 / self.turn_deg)

    @property
    def turn_rad(self) -> float:
        return math.radians(self.turn_deg)

    @property
    def beams_per_sector(self) -> int:
        return round(self.num_beams * self.turn_deg / self.fov_deg)

    @property
    def fov_sectors(self) -> int:
        return round(self.fov_deg / self.turn_deg)

    @property
    def crop_scale(self) -> float:
        """Map cells per crop pixel (1.0 in the preset: 4 m at 16 cells/m on 64 pixels)."""
        return self.crop_m * self.cells_per_m / self.crop_cells

    @property
    def window_radius_cells(self) -> int:
        """Half-size of the local window a step works in: laser range and crop corners fit."""
        crop_reach = (self.crop_cells / 2 + 1) * self.crop_scale * math.sqrt(2)
        return math.ceil(max(self.laser_range_cells + 1, crop_reach))

    @property
    def margin_cells(self) -> int:
        """Occupied border the env adds around each map so no kernel indexes off the canvas:
        the window radius, 8 cells of word alignment, and one forward move with the robot disc."""
        move_reach = self.forward_cells + self.robot_radius_cells + 2
        return math.ceil(max(self.window_radius_cells + 8, move_reach))


def _is_whole(x: float) -> bool:
    return abs(x - round(x)) < 1e-9
