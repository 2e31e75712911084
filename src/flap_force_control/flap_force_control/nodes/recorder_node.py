"""``recorder`` node: records the flap-force topics into a rosbag2 bag (via ``rosbags``).

Subscribes to the contract topics (parameter ``topics``, relative names, so a namespace
per cell works) with raw (serialised CDR) subscriptions and writes every received message
with its receive time stamp into a rosbag2 bag (mcap by default, or sqlite3), message
definitions and RIHS01 hashes embedded for every type. Writing happens in a separate
thread fed by a queue, so 1 kHz topics never wait on the disk in the executor.

QoS: keep-last best-effort volatile subscriptions (they match both best-effort and
reliable publishers); the topics in ``latched_topics`` (default ``force_setpoint``) are
subscribed reliable + transient local so that the last setpoint published before the
recorder started is recorded too (this matches the contract's reliable, transient-local
setpoint publisher).

On SIGINT/SIGTERM the node stops its subscriptions, drains the queue, closes the bag
(``metadata.yaml`` included) and logs a summary. Messages it could not write (queue
overflow or a write error) are counted and reported in the log and on ``/diagnostics``.

Parameters (all read-only, defaults in ``config/recorder.yaml``):

* ``topics`` (string[]): topics to record;
* ``latched_topics`` (string[]): subset subscribed reliable + transient local;
* ``output`` (string): bag directory; '' = ``rosbag2_YYYY_MM_DD-HH_MM_SS`` in the cwd;
* ``storage`` (string): ``mcap`` or ``sqlite3``;
* ``max_bag_size`` (int, bytes): split size, 0 = no split;
* ``max_bag_duration`` (double, s): split duration, 0 = no split;
* ``flush_period`` (double, s): how often written data is made durable;
* ``max_queue`` (int, messages): pending messages before new ones are dropped;
* ``qos_depth`` (int): subscription history depth;
* ``diagnostics_period`` (double, s): status period on ``/diagnostics``.
"""

from __future__ import annotations

import collections
import importlib
import sys
import threading
import time
from dataclasses import dataclass
from typing import Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from flap_force_common import ros as rc
from flap_force_common.config import ConfigMixin
from flap_force_control.bagio import CONTRACT_TYPES, BagError, BagWriter, make_typestore


@dataclass(frozen=True)
class RecorderConfig(ConfigMixin):
    """Settings of the recorder (the home of its parameter defaults).

    Topic lists, bag output (``output`` directory, ``storage`` plugin, split size [B] and duration
    [s], ``flush_period`` [s]), ``max_queue`` and ``qos_depth`` [messages], ``diagnostics_period``
    [s]; see :data:`SPECS`.
    """

    topics: tuple = ('force', 'chamber_pressure', 'cylinder_state', 'valve_command',
                     'valve_applied', 'force_setpoint', 'controller_state', 'metrics',
                     '/diagnostics', 'joint_states')
    latched_topics: tuple = ('force_setpoint',)
    output: str = ''
    storage: str = 'mcap'
    max_bag_size: int = 0            # [B]
    max_bag_duration: float = 0.0    # [s]
    flush_period: float = 1.0        # [s]
    max_queue: int = 200000          # [-]
    qos_depth: int = 1000            # [-]
    diagnostics_period: float = 1.0  # [s]


def _spec(name, description, unit='', lo=None, hi=None, **kw):
    return rc.ParamSpec(name, None, description, unit, lo, hi, read_only=True,
                        **kw).with_default_from(RecorderConfig())


#: The topic lists (read-only, declared with SPECS).
TOPIC_SPECS = [
    _spec('topics', 'Topics to record; relative names resolve in the node namespace.'),
    _spec('latched_topics', 'Topics subscribed reliable + transient local.'),
]
DEFAULT_TOPICS = list(RecorderConfig.topics)

#: Scalar parameters (all read-only: they fix the bag at start-up).
SPECS = [
    _spec('output', "Bag directory; '' = rosbag2_YYYY_MM_DD-HH_MM_SS (UTC) in the working "
          'directory.'),
    _spec('storage', 'Storage plugin.', choices=('mcap', 'sqlite3')),
    _spec('max_bag_size', 'Split when a file holds this many bytes; 0 = no split.', 'B',
          0, 2 ** 62),
    _spec('max_bag_duration', 'Split when a file spans this long; 0 = no split.', 's', 0.0, 1e9),
    _spec('flush_period', 'How often written data is made durable; 0 = only at split and close.',
          's', 0.0, 3600.0),
    _spec('max_queue', 'Pending messages before new ones are dropped (and counted).', '-',
          1, 10 ** 8),
    _spec('qos_depth', 'Subscription history depth.', '-', 1, 10 ** 6),
    _spec('diagnostics_period', 'Status period on /diagnostics.', 's', 0.01, 3600.0),
]


#: Publisher QoS of the contract (reliability, durability); others best effort, volatile.
#: Stored as the bag's offered_qos_profiles, which ``ros2 bag play`` republishes with.
CONTRACT_OFFERED_QOS = {
    'force_setpoint': (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
    'metrics': (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    '/diagnostics': (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    'joint_states': (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
}


def _offered_qos(name: str) -> QoSProfile:
    rel, dur = CONTRACT_OFFERED_QOS.get(name, (ReliabilityPolicy.BEST_EFFORT,
                                               DurabilityPolicy.VOLATILE))
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=rel, durability=dur)


def _import_msg(msgtype: str):
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def _rosbags_qos(profile: QoSProfile):
    """Rosbags Qos record of an rclpy profile (for the bag's offered_qos_profiles)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               QosTime(0, 0), QosTime(0, 0), QosLiveliness(int(profile.liveliness)),
               QosTime(0, 0), False)


class Recorder(Node):
    """Bag recorder node.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``parameter_overrides``, ``context``, ...).

    Raises
    ------
    ValueError
        A parameter out of range or not one of its choices (message names it).
    BagError
        The output exists already, or the message definitions are not found.
    """

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)

        v = rc.declare(self, TOPIC_SPECS + SPECS)
        topics, latched = list(v['topics']), list(v['latched_topics'])
        output, storage = v['output'], v['storage']
        max_size, max_dur, flush = v['max_bag_size'], v['max_bag_duration'], v['flush_period']
        self._max_queue = int(v['max_queue'])
        depth = int(v['qos_depth'])
        diag_period = float(v['diagnostics_period'])

        if not output:
            output = time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S', time.gmtime())
        self.bag_path = output
        self._typestore = make_typestore()
        self._writer = BagWriter(output, self._typestore, storage=storage,
                                 max_bag_size=int(max_size), max_bag_duration=float(max_dur),
                                 flush_period=float(flush))
        self._depth = depth
        self._latched = {self.resolve_topic_name(t) for t in latched}
        self._queue: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self._stop = False
        self._closed = False
        self.received: Dict[str, int] = collections.Counter()
        self.dropped = 0
        self.write_failures = 0
        self._last_error = ''
        self._subs = {}
        self._pending: Dict[str, Optional[str]] = {}
        self._relative: Dict[str, str] = {}
        for t in topics:
            full = self.resolve_topic_name(t)
            self._relative[full] = t
            self._pending[full] = CONTRACT_TYPES.get(t) or CONTRACT_TYPES.get(full)
        self._thread = threading.Thread(target=self._write_loop, name='bag_writer', daemon=True)
        self._thread.start()
        self._subscribe_pending()
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diag_timer = self.create_timer(diag_period, self._publish_diagnostics)
        self._graph_timer = (self.create_timer(1.0, self._subscribe_pending)
                             if self._pending else None)
        self.get_logger().info(f'recording {len(topics)} topic(s) into {output} ({storage})')

    # -- subscriptions ----------------------------------------------------------------
    def _subscribe_pending(self) -> None:
        if not self._pending:
            return
        graph = None
        for full, msgtype in list(self._pending.items()):
            if msgtype is None:
                if graph is None:
                    graph = dict(self.get_topic_names_and_types())
                types = graph.get(full)
                if not types:
                    continue     # not on the graph yet; try again later
                msgtype = types[0]
            try:
                cls = _import_msg(msgtype)
                if msgtype not in self._typestore.fielddefs:
                    self._register_type(msgtype)
                if full in self._latched:
                    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                                     reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
                else:
                    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._depth,
                                     reliability=ReliabilityPolicy.BEST_EFFORT,
                                     durability=DurabilityPolicy.VOLATILE)
                offered = _offered_qos(self._relative.get(full, full))
                self._writer.add_topic(full, msgtype, [_rosbags_qos(offered)])
                self._subs[full] = self.create_subscription(
                    cls, full, lambda data, topic=full: self._on_message(topic, data), qos,
                    raw=True)
                del self._pending[full]
            except Exception as err:  # unknown type: report, keep the rest recording
                self.get_logger().error(f'cannot record {full} ({msgtype}): {err}')
                self._last_error = f'{full}: {err}'
                del self._pending[full]
        if not self._pending and getattr(self, '_graph_timer', None) is not None:
            self._graph_timer.cancel()

    def _register_type(self, msgtype: str) -> None:
        """Register a type not in the Jazzy store from its installed .msg file."""
        from pathlib import Path

        from ament_index_python.packages import get_package_share_directory
        from rosbags.typesys import get_types_from_msg

        pkg, kind, name = msgtype.split('/')
        text = (Path(get_package_share_directory(pkg)) / kind / f'{name}.msg').read_text()
        self._typestore.register(get_types_from_msg(text, msgtype))

    def _on_message(self, topic: str, data: bytes) -> None:
        stamp = self.get_clock().now().nanoseconds
        self.received[topic] += 1
        with self._cv:
            if len(self._queue) >= self._max_queue:
                self.dropped += 1
                return
            self._queue.append((topic, stamp, data))
            self._cv.notify()

    # -- writer thread ----------------------------------------------------------------
    def _write_loop(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    if not self._cv.wait(timeout=max(self._writer.flush_period, 0.1)):
                        break
                items = list(self._queue)
                self._queue.clear()
                stop = self._stop
            for topic, stamp, data in items:
                try:
                    self._writer.write(topic, stamp, data)
                except Exception as err:
                    self.write_failures += 1
                    self._last_error = f'{topic}: {err}'
            if not items and self._writer.flush_period:
                try:
                    self._writer.flush()
                except Exception as err:
                    self._last_error = f'flush: {err}'
            if stop:
                with self._cv:
                    if self._queue:
                        continue
                # close in this thread: sqlite3 connections belong to the thread that made them
                try:
                    self._writer.close()
                except Exception as err:
                    self.write_failures += 1
                    self._last_error = f'close: {err}'
                return

    # -- status -----------------------------------------------------------------------
    def status(self) -> Dict[str, object]:
        """Counters: received, written, dropped, write_failures, queued, splits."""
        return {
            'received': int(sum(self.received.values())),
            'written': int(self._writer.message_count),
            'dropped': int(self.dropped),
            'write_failures': int(self.write_failures),
            'queued': len(self._queue),
            'splits': len(self._writer.splits),
        }

    def _publish_diagnostics(self) -> None:
        st = self.status()
        lost = st['dropped'] + st['write_failures']
        status = DiagnosticStatus()
        status.name = f'{self.get_name()}: recorder'
        status.hardware_id = str(self.bag_path)
        status.level = DiagnosticStatus.WARN if lost else DiagnosticStatus.OK
        status.message = (f'{lost} message(s) could not be written' if lost
                          else f'recording into {self.bag_path}')
        status.values = [KeyValue(key=k, value=str(v)) for k, v in st.items()]
        # per topic: a topic whose publisher is not (yet) matched shows 0 here, or is missing
        status.values += [KeyValue(key=f'received {t}', value=str(n))
                          for t, n in sorted(self.received.items())]
        status.values += [KeyValue(key=f'waiting for {t}', value='not on the graph yet')
                          for t in sorted(self._pending)]
        if self._last_error:
            status.values.append(KeyValue(key='last_error', value=self._last_error))
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self._diag_pub.publish(arr)

    # -- shutdown ---------------------------------------------------------------------
    def close(self) -> None:
        """Close the bag on stop (``flap_force_common.ros.run``), whatever state rclpy is in.

        Then publish the final counters while the context is still valid.
        """
        self.close_bag()
        if self.context.ok():
            self._publish_diagnostics()

    def close_bag(self) -> Dict[str, object]:
        """Stop recording, write what is queued, close the bag (idempotent).

        Returns
        -------
        dict
            Final counters (see :meth:`status`).
        """
        if self._closed:
            return self.status()
        for sub in list(self._subs.values()):
            try:
                self.destroy_subscription(sub)
            except Exception:
                pass
        self._subs.clear()
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join()
        self._closed = True
        st = self.status()
        lost = st['dropped'] + st['write_failures']
        msg = (f"bag {self.bag_path} closed: {st['written']} of {st['received']} received "
               f"message(s) written in {st['splits']} file(s)")
        if lost:
            self.get_logger().warning(f'{msg}; {lost} could not be written '
                                      f"(dropped {st['dropped']}, failed {st['write_failures']}"
                                      + (f', last error: {self._last_error}' if self._last_error
                                         else '') + ')')
        else:
            self.get_logger().info(msg)
        return st


def main(args=None) -> int:
    """Console script ``recorder``: record until SIGINT/SIGTERM, then close the bag.

    Returns the exit status: 0, or 2 when the parameters are refused (one line on stderr).

    :func:`flap_force_common.ros.run` replaces rclpy's signal handlers by ones that only set
    a flag, so the bag is closed (and the final status logged and published) while the context
    is still valid; a second signal is ignored rather than interrupting the close. rclpy's
    EventsExecutor costs about half the CPU per message of the SingleThreadedExecutor, which
    matters at 1 kHz on several topics.
    """
    return rc.main_with_executor('recorder', Recorder, args=args, default=None,
                                 specs=[*TOPIC_SPECS, *SPECS],
                                 description=__doc__,
                                 refused=(BagError, ValueError, InvalidParameterValueException),
                                 stop_timeout=60.0)


if __name__ == '__main__':
    sys.exit(main())
