"""Shared look of every figure: IEEE column sizes, ~8 pt fonts, one colour/marker/label per system.

A *system* is the pair ``(algo, n_elements)`` of the tidy tables (risjam.storage.schema).  The six systems of the paper's
Section V are listed in :data:`SYSTEMS` in the order of the panels of Fig. 4; the non-learning references and the
model-based planner in :data:`REFERENCES` (greys and dark colours, dotted/dash-dotted: yardsticks, not contenders).  A
reference on another RIS size keeps its colour and gets ", N=<n>" in its label.  Any other system found in the data
gets a generated label: a system trained with b-bit phases, ``<algo>-b<b>``, its system's colour with a dotted line;
a *user system* (a run's ``--label``, a scored policy) a colour and marker of :data:`USER_COLORS` / :data:`USER_MARKERS`,
a palette apart from every committed system's, with its own dash-dot line.  Within a figure the user systems get the
palette in order (:func:`user_systems`, set by the renderer), so no two share a colour or a marker.  A figure that
leaves a user system out says so (:func:`risjam.figures.render.draw`'s notices and footnote).
"""

from __future__ import annotations

import contextlib
import io
import zlib
from collections.abc import Iterator
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")  # figures are files, never windows

import matplotlib as mpl  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

COLUMN_W = 3.5  # IEEE single-column width, inches
PAGE_W = 7.16  # IEEE two-column (figure*) width, inches
PNG_DPI = 200

RC = {
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 6.5,
    "legend.title_fontsize": 6.5,
    "legend.framealpha": 0.85,
    "legend.handlelength": 2.2,
    "lines.linewidth": 1.0,
    "lines.markersize": 4,
    "axes.linewidth": 0.6,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.5,
    "axes.grid": True,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "pdf.fonttype": 42,  # embed TrueType: editable text, accepted by IEEE PDF checks
    "ps.fonttype": 42,
    "savefig.dpi": PNG_DPI,
}


@dataclass(frozen=True)
class SystemStyle:
    algo: str
    n_elements: int
    label: str
    color: str
    marker: str
    linestyle: str | tuple  # a matplotlib line style: name or (offset, dash pattern)

    @property
    def key(self) -> tuple[str, int]:
        return (self.algo, self.n_elements)


#: The paper's six systems, in the panel order (a)-(f) of Fig. 4.
SYSTEMS: tuple[SystemStyle, ...] = (
    SystemStyle("td3", 20, "TD3, N=20", "#1f77b4", "o", "-"),
    SystemStyle("td3", 40, "TD3, N=40", "#6a3d9a", "s", "-"),
    SystemStyle("baseline2", 20, "Baseline 2 (N=20, full CSI)", "#2ca02c", "D", "-."),
    SystemStyle("ddpg", 20, "DDPG, N=20", "#ff7f0e", "^", "--"),
    SystemStyle("ddpg", 40, "DDPG, N=40", "#d62728", "v", "--"),
    SystemStyle("baseline1", 0, "Baseline 1 (w/o RIS)", "#7f7f7f", "x", ":"),
)
#: Non-learning reference flights (the baselines layer's references module) and the model-based planner, N=20 RIS.
REFERENCES: tuple[SystemStyle, ...] = (
    SystemStyle("straight", 20, "Straight, θ=0", "#000000", "8", ":"),
    SystemStyle("straight-cophase", 20, "Straight + co-phased RIS", "#8c564b", "*", "-."),
    SystemStyle("straight-dinkelbach", 20, "Straight + Dinkelbach RIS", "#e377c2", "h", (0, (5, 1.5, 1, 1.5, 1, 1.5))),
    SystemStyle("baseline3", 20, "Baseline 3 (planned, full CSI)", "#17becf", "p", (0, (6, 2))),
)
_BY_KEY = {s.key: s for s in (*SYSTEMS, *REFERENCES)}
_REF_BY_ALGO = {s.algo: s for s in REFERENCES}
_SPARE = ("#bcbd22", "#393b79", "#637939", "#843c39", "#7b4173", "#3182bd")
_SPARE_MARKERS = ("P", "X", "H", "<", ">")
#: user systems' palette: hues and markers no committed system uses (tests/test_figures.py checks the distances)
USER_COLORS = ("#e6ab02", "#00a087", "#ff4fa0", "#00468b", "#a6761d", "#5ec962", "#800000", "#8a2be2")
USER_MARKERS = ("P", "X", "H", "d", "<", ">", "8", "1")
USER_LINESTYLE = (0, (3, 1, 1, 1))  # dash-dot, dense: no committed system's line
_USER_ORDER: dict[tuple[str, int], int] = {}  # user system -> palette index (user_systems())
#: markers of a system trained at b-bit phases (its system's colour, a marker of its own: Figs 7-8 show markers)
_BITS_MARKERS = ("d", "<", ">", "1", "2")
_NAMES = {"td3": "TD3", "ddpg": "DDPG", "baseline1": "Baseline 1", "baseline2": "Baseline 2"}


def system_style(algo: str, n_elements: int) -> SystemStyle:
    """Style of a system; systems outside :data:`SYSTEMS` / :data:`REFERENCES` get a generated label and a spare
    colour (a reference on another N keeps its own style, labelled with its N)."""
    key = (str(algo), int(n_elements))
    if key in _BY_KEY:
        return _BY_KEY[key]
    base, sep, bits = key[0].rpartition("-b")
    if sep and bits.isdigit() and base:  # trained with b-bit phases (risjam.storage.schema.system_name): its system, dotted
        s = system_style(base, key[1])
        marker = next(m for m in (*_BITS_MARKERS[int(bits) % len(_BITS_MARKERS):], *_BITS_MARKERS) if m != s.marker)
        return SystemStyle(key[0], key[1], f"{s.label}, trained at b={bits}", s.color, marker, (0, (1, 1.2)))
    if key[0] in _REF_BY_ALGO:
        ref = _REF_BY_ALGO[key[0]]
        return SystemStyle(key[0], key[1], f"{ref.label}, N={key[1]}", ref.color, ref.marker, ref.linestyle)
    name = _NAMES.get(key[0], key[0])
    # a run label (bring-your-own agent): its place among the figure's user systems, else a stable hash of its name
    idx = _USER_ORDER.get(key, zlib.crc32(f"{key[0]} {key[1]}".encode()))
    return SystemStyle(key[0], key[1], f"{name}, N={key[1]}", USER_COLORS[idx % len(USER_COLORS)],
                       USER_MARKERS[(idx + idx // len(USER_COLORS)) % len(USER_MARKERS)], USER_LINESTYLE)


def is_user_system(algo: str, n_elements: int) -> bool:
    """Whether a system is none of the committed ones (the paper's, the references, their b-bit variants)."""
    key = (str(algo), int(n_elements))
    base, sep, bits = key[0].rpartition("-b")
    if sep and bits.isdigit() and base:
        return is_user_system(base, key[1])
    return key not in _BY_KEY and key[0] not in _REF_BY_ALGO


@contextlib.contextmanager
def user_systems(keys) -> Iterator[list[tuple[str, int]]]:
    """Within the block, the user systems among ``keys`` take the palette in sorted order (distinct colours and
    markers for up to len(USER_COLORS) of them); yields them sorted."""
    users = sorted({(str(a), int(n)) for a, n in keys if is_user_system(a, n)})
    saved = dict(_USER_ORDER)
    _USER_ORDER.clear()
    _USER_ORDER.update({k: i for i, k in enumerate(users)})
    try:
        yield users
    finally:
        _USER_ORDER.clear()
        _USER_ORDER.update(saved)


def system_order(keys: list[tuple[str, int]]) -> list[tuple[str, int]]:
    """Sort system keys: the paper's systems first (Fig. 4 order), then the references, then any others
    alphabetically."""
    known = [s.key for s in SYSTEMS if s.key in keys]
    refs = sorted((k for k in set(keys) if k[0] in _REF_BY_ALGO),
                  key=lambda k: ([s.algo for s in REFERENCES].index(k[0]), k[1]))
    other = sorted(k for k in set(keys) if k not in _BY_KEY and k[0] not in _REF_BY_ALGO)
    return known + refs + other


@contextlib.contextmanager
def style() -> Iterator[None]:
    """rc context of every figure (creation and saving both run inside it)."""
    with mpl.rc_context(RC):
        yield


def new_figure(width: float, height: float) -> Figure:
    """A constrained-layout figure of the given size in inches (not registered with pyplot's state)."""
    return Figure(figsize=(width, height), layout="constrained")


#: file metadata without dates or version stamps, so that unchanged data re-plots to byte-identical files
METADATA = {"pdf": {"CreationDate": None, "ModDate": None, "Creator": None, "Producer": None},
            "png": {"Software": None}}


def to_bytes(fig: Figure, fmt: str) -> bytes:
    """Render ``fig`` to PDF/PNG bytes (PNG at :data:`PNG_DPI`): the same figure gives the same bytes, whenever."""
    buf = io.BytesIO()
    with style():
        fig.savefig(buf, format=fmt, dpi=PNG_DPI, bbox_inches="tight", pad_inches=0.02, metadata=METADATA.get(fmt))
    return buf.getvalue()


def close(fig: Figure) -> None:
    """Release a figure (harmless for figures pyplot never saw)."""
    plt.close(fig)
