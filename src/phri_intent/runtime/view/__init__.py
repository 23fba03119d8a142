"""A live view of the forecast with rerun-sdk: ``--view`` on simulate, predict, serve, ros.

The view is a sink: the commands compute, then hand each step's data to
:meth:`ForecastView.log_step`, which only stores it. Every ``flush_every`` steps the
stored rows go to rerun in one columnar batch per entity (``send_columns``), so a step
costs a few array copies and the rerun calls are shared by ``flush_every`` steps
(``bench/latency.py``, rows ``serve-handle`` and ``serve-handle+view``). With the
default 12 steps the viewer is refreshed about 10 times a second at 125 Hz.

Entities (stable paths; positions in m, the first three axes of the dof, zero-padded,
so a 2-DoF task lies in the plane z = 0):

========================  =============================================================
``world/tip``             the measured tip position x, one point per step
``world/forecast``        the forecast x_{T+1..T+N} (m), a line strip of N points per step
``world/nominal``         the nominal reference x_ref_r, one point per step
``world/intention``       the person's intended position x_ref_h, where a simulation knows it
``world/trail/tip``       the tip's path over the last ``trail`` samples (one in 4), a strip
``world/trail/nominal``   the nominal path so far, likewise
``world/trail/intention`` the intended path so far, likewise (simulation only)
``plots/force/human``     the human force u_h (N), one series per axis
``plots/force/robot``     the robot effort u_r (N), where known
``plots/alpha``           the assistance level alpha, where known
``episode``               a text line at the start of each episode (its name)
========================  =============================================================

Timelines: ``t``, the sample time (s, as the data gives it), and ``step``, the view's
running step count, which keeps episodes apart when their sample times start again at 0
(a step whose time goes back starts a new episode: the trails start afresh).

Where the view goes (:func:`open_view`, the ``--view [TARGET]`` flag):

* no target (``--view``): spawn the native viewer, or connect to one already running on
  the default port 9876 (``rerun`` from the same pip package);
* ``FILE.rrd``: record to that file instead (open it later with ``rerun FILE.rrd``); an
  existing file is refused, so a recording is never overwritten;
* ``rerun+http://HOST:PORT/proxy``: stream to a viewer elsewhere (started with
  ``rerun --serve-grpc`` or a plain ``rerun``).

A bare ``--view`` where no viewer listens on 9876 and there is no display is refused with
the two alternatives. rerun-sdk is imported only inside :func:`import_rerun` (by
:func:`open_view` and :func:`read_counts`); without it the error names the package and the
extra to install (``pip install 'phri-intent[view]'``), and nothing else needs it.
"""

from phri_intent.runtime.view.sink import (
    ENTITIES,
    FLUSH_EVERY,
    TRAIL,
    TRAIL_EVERY,
    ForecastView,
    controller_alpha,
    episode_alphas,
)
from phri_intent.runtime.view.target import (
    VIEWER,
    ViewTargetError,
    ViewUnavailableError,
    check_view_target,
    import_rerun,
    open_view,
    read_counts,
)

__all__ = [
    "ENTITIES",
    "FLUSH_EVERY",
    "TRAIL",
    "TRAIL_EVERY",
    "VIEWER",
    "ForecastView",
    "ViewTargetError",
    "ViewUnavailableError",
    "check_view_target",
    "controller_alpha",
    "episode_alphas",
    "import_rerun",
    "open_view",
    "read_counts",
]
