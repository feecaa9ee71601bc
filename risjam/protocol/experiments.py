"""The beyond-the-paper experiments by name (``risjam beyond <name>``, ``reproduce-all``'s beyond step): Figs 12-15
(:mod:`risjam.protocol.beyond`) and Fig 16 (:mod:`risjam.protocol.validity`)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from risjam.protocol.beyond import run_csi, run_jammer_motion, run_phase_bits, run_ris_size
from risjam.protocol.validity import run_validity

EXPERIMENTS: dict[str, Callable[..., Path]] = {"csi": run_csi, "phase-bits": run_phase_bits,
                                               "jammer-motion": run_jammer_motion, "ris-size": run_ris_size,
                                               "validity": run_validity}
