"""GPINetNode (``gpinet_register`` unless remapped): pair registration or scan-to-scan odometry.

Subscription callbacks only pair messages by stamp and hand the newest job to one worker
thread (``LatestSlot``); all Open3D / torch work happens there. A failed registration publishes
nothing and says why on /diagnostics and in the log; an exception in the worker is logged with
its context and the node keeps serving.

Pair mode:     source_points + target_points -> transform, correspondences, aligned_points
Odometry mode: points -> odometry of base_frame (or the cloud frame), /tf with publish_tf
Both:          /diagnostics, ~/reset (std_srvs/Trigger), validated runtime parameter updates

/diagnostics values: counters (received, processed, published, failed, skipped, errors, stale,
dropped, discarded_by_reset, pending, in_progress, unpaired, nonfinite_dropped, inputs_missed:
an estimate of the inputs lost upstream, from stamp gaps), the latest outcome (message,
stamp_ns of the input it is about, confidence, per-stage times, latency_ms) and standing notes
(frames, last_dropped_input, last_unpaired_input, last_missed_input). The status is named after
the node's actual (remapped) name.
Odometry mode accounts for every scan received, in every /diagnostics message: received =
processed (registration ran: published, failed, or its result withheld after a reset) + skipped
(unusable input) + errors (worker exception) + stale (duplicate or out-of-order stamp) +
dropped (replaced by a newer scan before the worker took it) + discarded_by_reset (pending when
~/reset came) + pending + in_progress. The worker loop counts a job's outcome once, and under
the lock the snapshot is taken with (LatestSlot). A publisher counts the scans lost in
transport as the ones it sent minus ``received``.
doc/bad_input.md lists what each bad input gives.

Profile ``auto`` (the default): the worker resolves it (core/auto.py) on the first pair (pair
mode) or the first scan (odometry) and keeps that config until ~/reset, after which the next
input resolves it again. The core fields given in a params file or by ``-p`` (and those set at
run time) win over the measured ones. Resolution logs the scale once and sets the scale
parameters to the values in use, so that ``ros2 param get`` tells the truth; ``profile`` stays
``auto`` (read-only, what was asked for) and /diagnostics carries ``scale`` (the report),
``scale_m`` and ``preset`` (the resolved profile). Until then the parameters hold the
placeholders of profile_config('auto') and /diagnostics says ``scale: auto, resolved on the
first input``.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
import signal
import sys
import threading
import time
import traceback
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from gpinet_ros.core.auto import resolve_auto
from gpinet_ros.core.config import flatten, get_field, with_overrides
from gpinet_ros.core.device import check_device
from gpinet_ros.core.profiles import AUTO
from gpinet_ros.core.geometry import invert
from gpinet_ros.ros.conversions import (cloud_point_times, cloud_to_xyz, matrix_to_odometry,
                                        matrix_to_transform, stamp_to_ns, xyz_to_cloud)
from gpinet_ros.ros.frames import BaseFromSensor
from gpinet_ros.ros.graph import foreign_types, foreign_types_text
from gpinet_ros.ros.handoff import GapDetector, LatestSlot, StampPairer
from gpinet_ros.ros.markers import correspondence_markers, rejected_markers
from gpinet_ros.ros.node_config import NODE_NAME, Topics
from gpinet_ros.ros.outputs import (diagnostics_array, fill_twist, odometry_values,
                                    transform_covariance)
from gpinet_ros.ros.params import (apply_updates, cli_overrides, declare_config,
                                   given_core_params, missing_params_file, params_files,
                                   unchanged_read_only, unmatched_params_files)
from gpinet_ros.ros.transport import apply_transport_profile

# OpenMP (small_gicp, Open3D, torch) threads that sleep when idle instead of spinning: on a
# shared machine spinning threads stall the KD-tree searches of every scan (3x on 2 busy
# cores). Read when the runtime loads, i.e. before the core is imported in GPINetNode().
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')


class StartupError(ValueError):
    """The node cannot start (bad parameter, device or weights); already logged in one line."""


@dataclass
class _Job:
    kind: str               # 'pair' | 'odometry'
    generation: int         # reset() bumps it; results of older jobs are discarded
    msgs: tuple             # (source, target) or (scan,)
    received: float         # time.monotonic() at the callback


class GPINetNode(Node):
    """The registration node; see the module docstring for topics and behaviour."""

    def __init__(self, argv: Sequence[str] = (), **kwargs: Any) -> None:
        """``argv``: the command line (main passes it) for the params-file and ``-p`` checks."""
        super().__init__(NODE_NAME, **kwargs)
        self._name = self.get_fully_qualified_name()
        try:
            self._setup_core(argv)
        except (ValueError, InvalidParameterValueException,
                InvalidParameterTypeException) as exc:
            text = ' '.join(str(exc).split())
            self.get_logger().fatal(f'{self._name} cannot start: {text}')
            Node.destroy_node(self)
            raise StartupError(text) from None
        from gpinet_ros.core.odometry import OdometryEstimator

        self._odometry = OdometryEstimator(self._registrator)
        if self._fallback:
            self.get_logger().warning(self._fallback)
        self._wanted_core = self._core                  # set by post-set, applied by the worker
        self._lock = threading.Lock()
        self._slot = LatestSlot()
        self._stop = threading.Event()
        self._generation = 0
        self._stats: dict[str, Any] = {
            'received': 0, 'processed': 0, 'published': 0, 'failed': 0, 'skipped': 0,
            'errors': 0, 'stale': 0, 'nonfinite_dropped': 0}
        self._last: dict[str, Any] = {'level': 'ok', 'message': 'waiting for input'}
        self._notes: dict[str, str] = {}   # standing remarks on /diagnostics (frames, drops)
        self._job_stamp = 0                 # source (or scan) stamp of the job last reported
        self._warned_frames: set[tuple[str, str]] = set()
        self._tgt_cache: tuple[Any, Any] | None = None      # (target msg, its CloudFeatures)
        self._odom_last_stamp = -1
        self._gaps = (GapDetector(), GapDetector())     # per input: source (or points), target
        self._base = BaseFromSensor(self)               # T_base_sensor, when base_frame is set
        self._base.prepare(self._cfg.base_frame, self._cfg.sensor_to_base)
        self._param_log: list[str] = []                 # one summary line per batch of sets
        self._param_log_timer = self.create_timer(0.2, self._log_param_updates)
        self._param_log_timer.cancel()
        self._make_io()
        self.add_on_set_parameters_callback(self._validate_params)
        self.add_post_set_parameters_callback(self._apply_params)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(self._cfg.diagnostics_period, self._publish_diagnostics)
        self._foreign: dict[str, tuple[str, ...]] = {}  # input topic -> other types on it
        self.create_timer(1.0, self._check_input_types)
        self.context.on_shutdown(self._stop.set)    # an external shutdown: the worker goes quiet
        self._worker = threading.Thread(target=self._work, name='gpinet_worker', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'{self._name} ready: mode {self._cfg.mode}, profile {self._core.profile}'
            f'{" (scales and preset from the first input)" if self._scale_due else ""}, '
            f'estimator {self._registrator.method} on {self._core.estimator.device}, '
            f'{"reliable" if self._cfg.qos.reliable else "best-effort"} inputs')

    def _setup_core(self, argv: Sequence[str]) -> None:
        """Parameters, device and estimator; ValueError (one line) when the node cannot run."""
        for path, keys in unmatched_params_files(params_files(argv), self._name):
            self.get_logger().warning(
                f'params file {path}: none of its node keys ({", ".join(keys) or "none"}) '
                f'selects this node ({self._name}), so none of its values applied; key it '
                "'/**:' or by the node's name")
        self._core, self._cfg = declare_config(self, cli=cli_overrides(argv))  # before torch
        self._requested = self._core            # profile auto: resolved on the first input
        self._given = given_core_params(self)   # these win over auto's
        self._scale_due = self._core.profile == AUTO
        self._resolving = False                 # the worker is setting the resolved values
        self._fallback = ''
        try:
            check_device(self._core.estimator.device)
        except ValueError as exc:
            if not self._core.estimator.fallback_to_nsm:
                raise
            self._fallback = f'{exc}; running network-free on the CPU (fallback_to_nsm)'
            self._core = with_overrides(self._core, {'estimator.method': 'nsm',
                                                     'estimator.device': 'cpu'})
            self._requested = with_overrides(self._requested, {'estimator.method': 'nsm',
                                                               'estimator.device': 'cpu'})
        from gpinet_ros.core.pipeline import Registrator

        self._Registrator = Registrator
        # auto: the placeholder preset checks weights and device at start; the worker builds
        # the resolved one on the first input
        self._registrator = Registrator(self._placeholder(self._core))
        self._fallback = '; '.join(x for x in (self._fallback,
                                               self._registrator.fallback_reason) if x)

    @staticmethod
    def _placeholder(core: Any) -> Any:
        """An unresolved auto config as the preset whose values its placeholders are
        (profile_config('auto') holds indoor's, core/config.py)."""
        return with_overrides(core, {'profile': 'indoor'}) if core.profile == AUTO else core

    # --- setup -----------------------------------------------------------------------------------
    def _make_io(self) -> None:
        cfg = self._cfg
        if cfg.qos.reliable:
            qos = QoSProfile(depth=cfg.qos.depth, reliability=ReliabilityPolicy.RELIABLE)
        else:
            qos = QoSProfile(depth=cfg.qos.depth, reliability=qos_profile_sensor_data.reliability,
                             durability=qos_profile_sensor_data.durability)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._tf_pub, self._tf_missing = None, False
        self._aligned_pub, self._aligned_lock = None, threading.Lock()
        if cfg.mode == 'pair':
            self._pairer = StampPairer(int(cfg.sync.slop * 1e9), cfg.sync.buffer_size,
                                       cfg.sync.latch_target)
            self._transform_pub = self.create_publisher(TransformStamped, Topics.TRANSFORM, 10)
            self._marker_pub = self.create_publisher(MarkerArray, Topics.CORRESPONDENCES, 10)
            self._advertise_aligned(cfg.publish_aligned)
            self._inputs = [
                self.create_subscription(PointCloud2, Topics.SOURCE, lambda m: self._on_pair_input(
                    StampPairer.SOURCE, m), qos),
                self.create_subscription(PointCloud2, Topics.TARGET, lambda m: self._on_pair_input(
                    StampPairer.TARGET, m), qos)]
        else:
            self._odom_pub = self.create_publisher(Odometry, Topics.ODOMETRY, 10)
            self._inputs = [self.create_subscription(PointCloud2, Topics.POINTS, self._on_scan,
                                                     qos)]
            if cfg.publish_tf:
                self._tf_pub = self._make_tf_publisher()

    def _make_tf_publisher(self) -> Any:
        if self._tf_missing:
            return None
        try:
            from tf2_msgs.msg import TFMessage     # absent from the PyPI wheels: TF is optional
        except ImportError:
            self._tf_missing = True
            self.get_logger().info('publish_tf: tf2_msgs is not installed, no /tf is '
                                   'broadcast (odometry is still published)')
            return None
        self._TFMessage = TFMessage
        return self.create_publisher(TFMessage, '/tf', 100)

    def _advertise_aligned(self, wanted: bool) -> None:
        """aligned_points exists only while publish_aligned is true (pair mode)."""
        with self._aligned_lock:
            if wanted and self._aligned_pub is None:
                self._aligned_pub = self.create_publisher(PointCloud2, Topics.ALIGNED, 5)
            elif not wanted and self._aligned_pub is not None:
                self.destroy_publisher(self._aligned_pub)
                self._aligned_pub = None

    # --- callbacks (executor thread): O(1), never block ------------------------------------------
    def _on_pair_input(self, side: int, msg: PointCloud2) -> None:
        now = time.monotonic()
        stamp = stamp_to_ns(msg.header.stamp)
        which = 'source' if side == StampPairer.SOURCE else 'target'
        with self._lock:
            self._stats['received'] += 1
            if side == StampPairer.SOURCE or not self._pairer.latch_target:
                self._check_gap(side, which, stamp)     # a latched map comes when it comes
            try:
                pair = self._pairer.add(side, stamp, msg)
            except ValueError as exc:
                self._stats['stale'] += 1
                self._notes['last_dropped_input'] = f'{which} cloud dropped: {exc}'
                self.get_logger().warning(f'{which} cloud dropped: {exc}',
                                          throttle_duration_sec=2.0)
                return
            if pair is not None:
                self._slot.put(_Job('pair', self._generation, pair, now))
            elif self._pairer.gap_ns is not None and not self._pairer.latch_target:
                # the other side has clouds, none close enough: clock or stamp trouble upstream
                slop, gap = self._pairer.slop_ns * 1e-9, self._pairer.gap_ns * 1e-9
                text = (f'{which} cloud at {stamp * 1e-9:.9f} s has no partner within sync.slop '
                        f'{slop:g} s (nearest {gap:.3f} s away): buffered, not registered')
                self._notes['last_unpaired_input'] = text
                self.get_logger().warning(text, throttle_duration_sec=2.0)

    def _on_scan(self, msg: PointCloud2) -> None:
        now = time.monotonic()
        stamp = stamp_to_ns(msg.header.stamp)
        with self._lock:
            self._stats['received'] += 1
            if stamp <= self._odom_last_stamp:
                self._stats['stale'] += 1
                kind = 'duplicate' if stamp == self._odom_last_stamp else 'out-of-order'
                text = (f'scan dropped: {kind} stamp {stamp * 1e-9:.9f} s (call reset after a '
                        'time jump)')
                self._notes['last_dropped_input'] = text
                self.get_logger().warning(text, throttle_duration_sec=2.0)
                return
            self._odom_last_stamp = stamp
            self._check_gap(0, 'scan', stamp)
            self._slot.put(_Job('odometry', self._generation, (msg,), now))

    def _check_gap(self, index: int, which: str, stamp: int) -> None:
        """Count and report inputs lost before this one (caller holds the lock)."""
        gaps = self._gaps[index]
        lost = gaps.add(stamp)
        if not lost:
            return
        text = (f'{lost} {which} input(s) missing before stamp {stamp * 1e-9:.3f} s: a gap of '
                f'{gaps.last_gap_ns * 1e-9:.3f} s against the observed period of '
                f'{gaps.period_ns * 1e-9:.3f} s (lost in transport? both ends need '
                'config/fastdds_large_messages.xml, or try qos.reliable)')
        self._notes['last_missed_input'] = text
        self.get_logger().warning(text, throttle_duration_sec=5.0)

    def _check_input_types(self) -> None:
        """Warn once (and say on /diagnostics) while an input topic carries another type."""
        cloud = 'sensor_msgs/msg/PointCloud2'
        expected = {sub.topic_name: cloud for sub in self._inputs}
        found = foreign_types(self.get_topic_names_and_types(), expected)
        if found == self._foreign:
            return
        self._foreign = found
        text = foreign_types_text(found, expected)
        with self._lock:
            if text:
                self._notes['input_type'] = text
            else:
                self._notes.pop('input_type', None)
        if text:
            self.get_logger().warning(text)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        with self._lock:
            self._generation += 1
            discarded = self._slot.clear()          # counted in discarded_by_reset
            self._odom_last_stamp = -1
            for gaps in self._gaps:                     # a time jump is not a loss
                gaps.reset()
            if self._cfg.mode == 'pair':
                self._pairer.reset()
        response.success = True
        response.message = ('trajectory reset' if self._cfg.mode == 'odometry'
                            else 'pair buffers and latched target cleared')
        if discarded:
            response.message += f' ({discarded} pending input discarded)'
        self.get_logger().info(f'reset: {response.message}')
        return response

    def set_parameters_atomically(self, parameter_list: list) -> SetParametersResult:
        """As rclpy's, but a read-only parameter set to its current value is a quiet success
        (`ros2 param load` of the shipped file), so rclpy's read-only refusal only meets real
        changes. The parameter services and ``set_parameters`` come through here."""
        same = unchanged_read_only(self, parameter_list)
        rest = [p for p in parameter_list if not any(p is q for q in same)]
        if not rest:
            return SetParametersResult(successful=True)
        return super().set_parameters_atomically(rest)

    def set_parameters(self, parameter_list: list) -> list:
        return [self.set_parameters_atomically([p]) for p in parameter_list]

    def _validate_params(self, params: list) -> SetParametersResult:
        try:
            apply_updates(self._wanted_core, self._cfg, params)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_params(self, params: list) -> None:
        if self._resolving:                         # the worker's own: already in effect
            return
        base = self._wanted_core
        core, cfg = apply_updates(base, self._cfg, params)
        core_names = set(flatten(base))
        given = {p.name: p.value for p in params if p.name in core_names}
        if given:                                   # set at run time: wins over auto's too
            self._given |= set(given)
            self._requested = with_overrides(self._requested, given)
        self._cfg = cfg
        if self._cfg.mode == 'pair':
            with self._lock:
                self._pairer.slop_ns = int(cfg.sync.slop * 1e9)
                self._pairer.latch_target = cfg.sync.latch_target
        if core is not base:
            self._wanted_core = core                # the worker rebuilds between jobs
        if cfg.mode == 'pair':
            self._advertise_aligned(cfg.publish_aligned)
        else:
            self._base.prepare(cfg.base_frame, cfg.sensor_to_base)
            if cfg.publish_tf and self._tf_pub is None:
                self._tf_pub = self._make_tf_publisher()
        # `ros2 param load` sets parameters one by one: log them together, once
        self._param_log.extend(f'{p.name}={p.value!r}' for p in params)
        if self._param_log_timer.is_canceled():
            self._param_log_timer.reset()

    def _log_param_updates(self) -> None:
        """One INFO line for the changes of the last 0.2 s (a whole `ros2 param load`)."""
        self._param_log_timer.cancel()
        names, self._param_log = self._param_log, []
        if names:
            text = ', '.join(names)
            text = text if len(text) <= 300 else text[:300] + ' ...'
            self.get_logger().info(f'parameters updated ({len(names)}): {text}')

    # --- worker thread ---------------------------------------------------------------------------
    def _work(self) -> None:
        seen_generation = 0
        while not self._stop.is_set():
            job = self._slot.take(timeout=0.1)
            if job is None:
                continue
            self._job_stamp = stamp_to_ns(job.msgs[0].header.stamp)   # named in each report
            outcome = 'processed'                           # exactly one per job taken
            try:
                self._apply_pending_core()
                if job.generation != seen_generation:
                    seen_generation = job.generation
                    self._reset_state()
                if job.kind == 'pair':
                    self._run_pair(job)
                else:
                    self._run_odometry(job)
            except ValueError as exc:                       # unusable input: skip it
                outcome = 'skipped'
                self._report('warn', f'{job.kind} input skipped: {exc}')
            except Exception as exc:  # noqa: BLE001 - the worker must survive anything
                if self._stop.is_set() or not self.context.ok():
                    break                               # shutting down: nothing to report
                outcome = 'errors'
                self.get_logger().error(
                    f'worker exception on {job.kind} job ({self._describe(job)}) at '
                    f'{_where(exc)}: {type(exc).__name__}: {exc}; node keeps serving',
                    throttle_duration_sec=1.0)
                self._report('error', f'internal error: {type(exc).__name__}: {exc}',
                             log=False)
            with self._lock:                                # counted and finished at once
                self._stats[outcome] += 1
                self._slot.finish()

    def _apply_pending_core(self) -> None:
        core = self._wanted_core
        if core is self._core:
            return
        old = self._registrator
        run = self._placeholder(core)               # auto: changed before the first input
        same = old.config.profile == run.profile    # shipped weights are the preset's
        self._registrator = self._Registrator(run, scorer=old.scorer if same else None)
        self._odometry.registrator = self._registrator  # the trajectory is kept
        self._core = core
        self._tgt_cache = None                          # its features used the old settings

    def _reset_state(self) -> None:
        self._odometry.reset()
        self._tgt_cache = None
        self._scale_due = self._requested.profile == AUTO     # re-resolved on the next input

    def _resolve_scale(self, *clouds: np.ndarray) -> None:
        """Profile auto: resolve the config on these clouds (once until ~/reset), log the
        scale, set the parameters to the values in use and note it for /diagnostics."""
        if not self._scale_due:
            return
        core, report = resolve_auto(self._requested, *clouds, explicit=self._given)
        self._scale_due = False
        self._wanted_core = core
        self._apply_pending_core()
        changed = [Parameter(name, value=get_field(core, name))
                   for name, value in flatten(core).items()
                   if name != 'profile' and self.has_parameter(name)
                   and self.get_parameter(name).value != value]
        self._resolving = True
        try:
            self.set_parameters(changed)
        finally:
            self._resolving = False
        with self._lock:
            self._notes.update(scale=report.text(), scale_m=report.scale, preset=report.preset)
        self.get_logger().info(f'scale: {report.text()} ({len(changed)} parameters set to '
                               'the values in use)')

    def _run_pair(self, job: _Job) -> None:
        src_msg, tgt_msg = job.msgs
        limit = self._core.preprocess.max_points
        t0 = time.perf_counter()
        src_xyz = self._convert(src_msg, 'source', limit)
        reused = self._tgt_cache is not None and self._tgt_cache[0] is tgt_msg
        if reused:
            tgt_f = self._tgt_cache[1]                  # latched map: features computed once
        else:
            tgt_xyz = self._convert(tgt_msg, 'target', limit)
            self._resolve_scale(src_xyz, tgt_xyz)
            tgt_f = self._features(tgt_xyz, 'target')
            self._tgt_cache = (tgt_msg, tgt_f)
        convert_ms = 1e3 * (time.perf_counter() - t0)
        src_f = self._features(src_xyz, 'source')
        result = self._registrator.register_features(src_f, tgt_f, reused_target=reused)
        src_frame, tgt_frame = src_msg.header.frame_id, tgt_msg.header.frame_id
        self._note_frames(src_frame, tgt_frame)
        cfg = self._cfg
        if not self._accept(job, result, convert_ms):
            if (cfg.markers.enabled and not result.success
                    and job.generation == self._generation):
                # nothing on `transform`; RViz shows the rejection in its own namespace
                self._marker_pub.publish(rejected_markers(
                    result.correspondences, result.transform, result.message, tgt_frame,
                    src_msg.header.stamp, cfg.markers.max_lines, cfg.markers.line_width))
            return
        stamp = src_msg.header.stamp
        T = result.transform
        self._transform_pub.publish(matrix_to_transform(T, stamp, tgt_frame, src_frame))
        if cfg.markers.enabled:
            self._marker_pub.publish(correspondence_markers(
                result.correspondences, result.inlier_mask, T, tgt_frame, stamp,
                cfg.markers.max_lines, cfg.markers.line_width))
        with self._aligned_lock:
            if self._aligned_pub is not None:
                aligned = src_xyz @ T[:3, :3].T + T[:3, 3]
                self._aligned_pub.publish(xyz_to_cloud(aligned, tgt_frame, stamp))
        self._published(job, result, convert_ms)

    def _run_odometry(self, job: _Job) -> None:
        """Track (or register globally) one scan; publish only an accepted pose, with the
        covariance of pose and twist from the ICP Hessian (core/odometry.py)."""
        (msg,) = job.msgs
        t0 = time.perf_counter()
        xyz = self._convert(msg, 'scan', self._core.preprocess.max_points)
        times = cloud_point_times(msg) if self._core.odometry.deskew else None
        convert_ms = 1e3 * (time.perf_counter() - t0)
        try:
            self._resolve_scale(xyz)
        except ValueError as exc:
            raise ValueError(f'scan cloud: {exc}') from None
        stamp_ns = stamp_to_ns(msg.header.stamp)
        try:
            step = self._odometry.update(xyz, stamp_ns * 1e-9, times)
        except ValueError as exc:
            raise ValueError(f'scan cloud: {exc}') from None
        if job.generation != self._generation:
            return                                      # a reset came in meanwhile
        if not step.accepted:
            self._count('failed')
            self._report('warn', f'registration failed, nothing published: {step.message}',
                         convert_ms=convert_ms, values=odometry_values(step))
            return
        cfg = self._cfg
        child = cfg.base_frame or msg.header.frame_id
        T_bs, note = self._base.get(cfg.base_frame, msg.header.frame_id, cfg.sensor_to_base)
        if note:                                        # once per frames setting
            self._notes['frames'] = note
            log = self.get_logger()
            (log.warning if self._base.assumed else log.info)(note)
        if T_bs is None:
            self._report('warn', f'odometry not published: no transform {child} <- '
                         f'{msg.header.frame_id} on TF yet (or set sensor_to_base)')
            return
        T_sb = invert(T_bs)
        pose = T_bs @ step.pose @ T_sb                  # the base's motion, as KISS-ICP does
        odom = matrix_to_odometry(pose, msg.header.stamp, cfg.odom_frame, child,
                                  transform_covariance(step.covariance, T_bs))
        if step.transform is not None and step.dt:
            fill_twist(odom, T_bs @ step.transform @ T_sb, int(step.dt * 1e9),
                       transform_covariance(step.step_covariance, T_bs))
        self._odom_pub.publish(odom)
        if self._tf_pub is not None and cfg.publish_tf:
            tf = matrix_to_transform(pose, msg.header.stamp, cfg.odom_frame, child)
            self._tf_pub.publish(self._TFMessage(transforms=[tf]))
        latency_ms = 1e3 * (time.monotonic() - job.received)
        # the pose is out: now what the next scan needs from this one (voxel map, range image)
        values = dict(odometry_values(step), time_prepare_next_ms=round(
            self._odometry.prepare_next(), 1))
        self._count('published')
        self._report('ok', step.message, convert_ms=convert_ms, latency_ms=latency_ms,
                     log=False, values=values)

    # --- worker helpers --------------------------------------------------------------------------
    def _convert(self, msg: PointCloud2, what: str, limit: int) -> np.ndarray:
        try:
            xyz = cloud_to_xyz(msg, max_points=limit)
        except ValueError as exc:
            frame = msg.header.frame_id or 'no frame'
            raise ValueError(f'{what} cloud ({frame}): {exc}') from None
        dropped = int(msg.width) * int(msg.height) - len(xyz)
        if dropped:                                     # NaN holes, Inf: dropped, counted
            with self._lock:
                self._stats['nonfinite_dropped'] += dropped
        return xyz

    def _features(self, xyz: np.ndarray, what: str) -> Any:
        try:
            return self._registrator.features(xyz)
        except ValueError as exc:
            raise ValueError(f'{what} cloud: {exc}') from None

    def _accept(self, job: _Job, result: Any, convert_ms: float) -> bool:
        """False (and reported) when the result must not be published."""
        if job.generation != self._generation:
            return False                                # a reset came in meanwhile
        if not result.success:
            self._count('failed')
            self._report('warn', 'registration failed, nothing published on transform: '
                         f'{result.message}', result=result, convert_ms=convert_ms)
            return False
        return True

    def _published(self, job: _Job, result: Any, convert_ms: float) -> None:
        self._count('published')
        latency = 1e3 * (time.monotonic() - job.received)
        msg = result.message if result is not None else 'first scan: odometry origin'
        self._report('ok', msg, result=result, convert_ms=convert_ms, latency_ms=latency,
                     log=False)

    def _note_frames(self, src_frame: str, tgt_frame: str) -> None:
        key = (src_frame, tgt_frame)
        if src_frame == tgt_frame:
            self._notes.pop('frames', None)
            return
        text = (f'source frame {src_frame!r} and target frame {tgt_frame!r} differ and no TF '
                'lookup is done: registering the clouds as given; transform maps '
                f'{src_frame!r} into {tgt_frame!r}')
        self._notes['frames'] = text
        if key not in self._warned_frames:              # once per frame pair
            self._warned_frames.add(key)
            self.get_logger().warning(text)

    def _describe(self, job: _Job) -> str:
        parts = []
        for m in job.msgs:
            h = m.header
            parts.append(f'{h.frame_id or "?"}@{h.stamp.sec}.{h.stamp.nanosec:09d} '
                         f'{m.width}x{m.height}')
        return ', '.join(parts)

    def _slot_counts(self) -> dict[str, int]:
        """The handoff's counts under their /diagnostics names (caller holds the lock)."""
        c = self._slot.counts()
        return {'dropped': c['dropped'], 'discarded_by_reset': c['discarded'],
                'pending': c['pending'], 'in_progress': c['in_progress']}

    def _count(self, key: str) -> None:
        with self._lock:
            self._stats[key] += 1

    def _report(self, level: str, message: str, result: Any = None, convert_ms: float = 0.0,
                latency_ms: float | None = None, log: bool = True,
                values: dict | None = None) -> None:
        """Record the latest outcome, log it (warnings throttled) and publish /diagnostics."""
        last: dict[str, Any] = {'level': level, 'message': message, 'stamp_ns': self._job_stamp}
        if result is not None:
            last.update(result.confidence())
            last['num_correspondences'] = result.num_correspondences
            last.update({f'time_{k}_ms': round(v, 1) for k, v in result.timings_ms.items()})
        last.update(values or {})
        last['time_convert_ms'] = round(convert_ms, 1)
        if latency_ms is not None:
            last['latency_ms'] = round(latency_ms, 1)
        with self._lock:
            self._last = last
        if log and level != 'ok':
            self.get_logger().warning(message, throttle_duration_sec=1.0)
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        with self._lock:
            values = dict(self._stats, **self._slot_counts(),
                          inputs_missed=sum(g.missed for g in self._gaps))
            if self._cfg.mode == 'pair':
                values['unpaired'] = self._pairer.unpaired
            if self._scale_due:
                values['scale'] = 'auto, resolved on the first input'
            values.update(self._notes)
            last = dict(self._last)
        level, message = last.pop('level'), last.pop('message')
        if values.get('input_type'):
            message = values['input_type'] if message == 'waiting for input' else message
            level = 'warn' if level == 'ok' else level
        if self._fallback:
            level = 'warn' if level == 'ok' else level
            message = f'{message} [{self._fallback}]'
        values.update(last, mode=self._cfg.mode, estimator=self._registrator.method)
        msg = diagnostics_array(f'{self._name.lstrip("/")}: registration', level, message,
                                values, self.get_name(), self.get_clock().now().to_msg())
        try:
            self._diag_pub.publish(msg)
        except Exception:  # noqa: BLE001 - the context may be going down at shutdown
            pass

    # --- teardown --------------------------------------------------------------------------------
    def destroy_node(self) -> None:
        self._stop.set()
        self._worker.join(timeout=1.0)
        if self._worker.is_alive():                     # its result is still published
            self.get_logger().info('stopping: waiting for the registration in progress')
            self._worker.join(timeout=30.0)
        if self.context.ok():
            with self._lock:
                counts = dict(self._stats, **self._slot_counts(),
                              inputs_missed=sum(g.missed for g in self._gaps))
            self.get_logger().info('stopped: ' + ', '.join(f'{k} {v}' for k, v in counts.items()
                                                           if k != 'nonfinite_dropped'))
        super().destroy_node()

    def config_snapshot(self) -> dict[str, Any]:
        """Flat view of both configs (for tests and introspection)."""
        return {**flatten(self._cfg), **flatten(self._core)}


def _where(exc: BaseException) -> str:
    """'file:line in function' of the innermost frame of an exception (log context)."""
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return 'unknown location'
    f = frames[-1]
    return f'{f.filename.rsplit("/", 1)[-1]}:{f.lineno} in {f.name}'


def main(args: list[str] | None = None) -> int:
    """Entry point of ``register_node``: spin until Ctrl-C / SIGTERM; 1 when startup fails.

    rclpy's own signal handler would shut the context down while the worker may still be
    publishing; ours only asks the spin loop to stop, and the worker is stopped and joined
    (``destroy_node``) before the context goes away.
    """
    argv = sys.argv if args is None else args
    missing = missing_params_file(argv)
    if missing is not None:                         # rcl would say it in two lines, with C paths
        print(f'{NODE_NAME}: --params-file {missing}: no such readable file', file=sys.stderr)
        return 1
    transport = apply_transport_profile()           # before rclpy.init creates the participant
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - e.g. a missing --params-file
        print(f'{NODE_NAME}: cannot initialise ROS: {exc}'.splitlines()[0], file=sys.stderr)
        return 1
    stop = threading.Event()
    node = None
    code = 0
    try:
        node = GPINetNode(argv=argv)
        node.get_logger().info(transport)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)     # wakes up to see the stop request
    except (KeyboardInterrupt, ExternalShutdownException):
        pass                                        # Ctrl-C during start-up, or shut down
    except StartupError:
        code = 1                                    # logged by the node in one line
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
