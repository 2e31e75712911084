"""rosbag2 input/output helpers built on ``rosbags`` (ROS-free).

Used by the ``recorder`` node (writing) and the ``analyze_bag`` tool (reading):

* :data:`CONTRACT_TYPES`: the topic contract (relative topic name -> message type);
* :func:`make_typestore`: the ROS 2 Jazzy type store plus the ``flap_force_msgs``
  definitions, parsed from the package's ``.msg`` files (so rosbags can generate the
  message definitions and RIHS01 hashes that go into every bag);
* :class:`BagWriter`: a rosbag2 writer (mcap or sqlite3) with optional splitting by size
  or duration (files ``<bag>_0.mcap``, ``<bag>_1.mcap`` ... as ``ros2 bag record``
  names them), periodic flushing so that a killed recorder loses at most about one flush
  period, and one ``metadata.yaml`` for all splits;
* :func:`open_reader`: an ``AnyReader`` over one bag (directory, or a bare ``.mcap`` /
  ``.db3`` file) with the bag's own message definitions, raising :class:`BagError` with a
  one-line reason for anything that is not a readable bag;
* :func:`recover_mcap` / :func:`recover_sqlite`: rebuild a readable bag from an ``.mcap`` file
  that lost its summary and footer (recorder killed with SIGKILL, power loss) or from a cut
  ``.db3`` file; ``python3 -m flap_force_control.bagio recover SRC DST`` on the command line.
"""

from __future__ import annotations

import os
import shutil
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence

import yaml

__all__ = [
    'CONTRACT_TYPES',
    'BagError',
    'msg_dir_candidates',
    'make_typestore',
    'BagWriter',
    'open_reader',
    'find_topic',
    'recover_mcap',
    'recover_sqlite',
    'recover',
    'recovery_hint',
    'read_metadata',
    'unfinished_files',
    'is_service_event',
]

#: The topic contract of ARCHITECTURE.md: relative topic name -> ROS 2 message type.
CONTRACT_TYPES: Dict[str, str] = {
    'force': 'geometry_msgs/msg/WrenchStamped',
    'chamber_pressure': 'sensor_msgs/msg/FluidPressure',
    'cylinder_state': 'sensor_msgs/msg/JointState',
    'valve_command': 'flap_force_msgs/msg/ValveCommand',
    'valve_applied': 'flap_force_msgs/msg/ValveCommand',
    'force_setpoint': 'flap_force_msgs/msg/ForceSetpoint',
    'controller_state': 'flap_force_msgs/msg/ControllerState',
    'metrics': 'flap_force_msgs/msg/TrackingMetrics',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'joint_states': 'sensor_msgs/msg/JointState',
}

CUSTOM_PACKAGE = 'flap_force_msgs'


class BagError(Exception):
    """A bag cannot be opened, read or written; ``str(err)`` is one line naming why."""


# --------------------------------------------------------------------------------------
# types
# --------------------------------------------------------------------------------------
def msg_dir_candidates() -> List[Path]:
    """Directories where the ``flap_force_msgs`` ``.msg`` files may live.

    The installed share directory (ament index) first, then the source tree next to
    this package (``src/flap_force_msgs/msg``), which also serves a symlink install.
    """
    out: List[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory
        out.append(Path(get_package_share_directory(CUSTOM_PACKAGE)) / 'msg')
    except Exception:  # not installed, or ament_index not importable
        pass
    here = Path(__file__).resolve()
    out.append(here.parents[2] / CUSTOM_PACKAGE / 'msg')
    return out


def make_typestore(msg_dir: Optional[os.PathLike] = None):
    """ROS 2 Jazzy type store with the ``flap_force_msgs`` types registered.

    Parameters
    ----------
    msg_dir : path-like, optional
        Directory holding ``ValveCommand.msg`` etc.; default: the first existing one of
        :func:`msg_dir_candidates`.

    Returns
    -------
    rosbags.typesys.store.Typestore

    Raises
    ------
    BagError
        No directory with the ``.msg`` files found.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    dirs = [Path(msg_dir)] if msg_dir is not None else msg_dir_candidates()
    for d in dirs:
        files = sorted(d.glob('*.msg')) if d.is_dir() else []
        if files:
            types = {}
            for f in files:
                types.update(get_types_from_msg(f.read_text(encoding='utf-8'),
                                                f'{CUSTOM_PACKAGE}/msg/{f.stem}'))
            store.register(types)
            return store
    raise BagError(f'no {CUSTOM_PACKAGE} .msg files found in: ' + ', '.join(str(d) for d in dirs))


# --------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------
@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: Sequence = ()
    count: int = 0


@dataclass
class _Split:
    index: int
    file_name: str
    start_ns: int = 2 ** 63 - 1
    end_ns: int = 0
    count: int = 0
    topic_counts: Dict[str, int] = field(default_factory=dict)


class BagWriter:
    """rosbag2 writer with splitting and periodic flushing (not thread-safe: one writer thread).

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist).
    typestore : rosbags Typestore
        Store that knows every message type to be written (see :func:`make_typestore`);
        it supplies the message definition and RIHS01 hash of each connection.
    storage : {'mcap', 'sqlite3'}
        Storage plugin; mcap is the Jazzy default.
    max_bag_size : int, optional
        Split when the current file holds this many payload bytes [B]; 0: no size split.
    max_bag_duration : float, optional
        Split when the current file spans this long in receive time [s]; 0: no split.
    flush_period : float, optional
        Wall-clock period [s] for making written data durable (mcap: close the pending
        chunk and flush the file; sqlite3: commit). 0 flushes only at close/split.

    Notes
    -----
    Each split is written by a ``rosbags.rosbag2.Writer`` into a scratch directory
    ``<bag>/<bag>_<i>/`` and moved to ``<bag>/<bag>_<i>.<ext>`` when it is complete;
    ``<bag>/metadata.yaml`` is rewritten after every completed split, so a recorder that
    is killed leaves a readable bag of its completed splits plus one unfinished file.
    """

    def __init__(self, path, typestore, *, storage: str = 'mcap', max_bag_size: int = 0,
                 max_bag_duration: float = 0.0, flush_period: float = 1.0):
        from rosbags.rosbag2 import StoragePlugin

        plugins = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise BagError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")
        if int(max_bag_size) < 0 or float(max_bag_duration) < 0 or float(flush_period) < 0:
            raise BagError('max_bag_size, max_bag_duration and flush_period must be >= 0')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already, not overwriting')
        self.path.mkdir(parents=True)
        self.storage = storage
        self._plugin = plugins[storage]
        self._ext = '.mcap' if storage == 'mcap' else '.db3'
        self.typestore = typestore
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(float(max_bag_duration) * 1e9)
        self.flush_period = float(flush_period)
        self.topics: Dict[str, _Topic] = {}
        self.splits: List[_Split] = []
        self._writer = None
        self._conns: Dict[str, object] = {}
        self._split_bytes = 0
        self._last_flush = time.monotonic()
        self._topic_meta: Dict[str, dict] = {}
        self.closed = False

    # -- topics ---------------------------------------------------------------------
    def add_topic(self, name: str, msgtype: str, qos: Sequence = ()) -> None:
        """Declare a topic (idempotent); it gets a connection in this and later splits.

        Raises
        ------
        BagError
            The type store does not know ``msgtype``, or the topic was declared with
            another type.
        """
        if name in self.topics:
            if self.topics[name].msgtype != msgtype:
                raise BagError(f'topic {name} already recorded as {self.topics[name].msgtype}, '
                               f'not {msgtype}')
            return
        if msgtype not in self.typestore.fielddefs:
            raise BagError(f'message type {msgtype} of topic {name} is unknown to the type store')
        self.topics[name] = _Topic(name, msgtype, tuple(qos))
        if self._writer is not None:
            self._add_connection(self.topics[name])

    def _add_connection(self, topic: _Topic) -> None:
        conn = self._writer.add_connection(topic.name, topic.msgtype, typestore=self.typestore,
                                           offered_qos_profiles=list(topic.qos))
        self._conns[topic.name] = conn
        self._topic_meta[topic.name] = {
            'name': topic.name, 'type': topic.msgtype, 'serialization_format': 'cdr',
            'type_description_hash': conn.digest,
        }

    # -- splits ---------------------------------------------------------------------
    def _scratch(self, index: int) -> Path:
        return self.path / f'{self.path.name}_{index}'

    def _open_split(self) -> None:
        from rosbags.rosbag2 import Writer

        index = len(self.splits)
        scratch = self._scratch(index)
        self._writer = Writer(scratch, version=9, storage_plugin=self._plugin)
        self._writer.open()
        self._conns = {}
        for topic in self.topics.values():
            self._add_connection(topic)
        self.splits.append(_Split(index, scratch.name + self._ext))
        self._split_bytes = 0

    def _close_split(self) -> None:
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        writer.close()
        split = self.splits[-1]
        scratch = self._scratch(split.index)
        os.replace(scratch / split.file_name, self.path / split.file_name)
        shutil.rmtree(scratch, ignore_errors=True)
        self._write_metadata()

    def _write_metadata(self) -> None:
        from rosbags.rosbag2.metadata import dump_qos_v9

        splits = [s for s in self.splits if s.count or s is self.splits[0]]
        starts = [s.start_ns for s in splits if s.count]
        ends = [s.end_ns for s in splits if s.count]
        start = min(starts) if starts else 0
        duration = (max(ends) - start) if ends else 0
        totals: Dict[str, int] = {}
        for s in splits:
            for k, v in s.topic_counts.items():
                totals[k] = totals.get(k, 0) + v
        info = {
            'version': 9,
            'storage_identifier': self.storage,
            'relative_file_paths': [s.file_name for s in splits],
            'duration': {'nanoseconds': int(duration)},
            'starting_time': {'nanoseconds_since_epoch': int(start)},
            'message_count': int(sum(s.count for s in splits)),
            'topics_with_message_count': [
                {'topic_metadata': dict(self._topic_meta[t.name],
                                        offered_qos_profiles=dump_qos_v9(list(t.qos))),
                 'message_count': int(totals.get(t.name, 0))}
                for t in self.topics.values() if t.name in self._topic_meta],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': s.file_name,
                       'starting_time': {
                           'nanoseconds_since_epoch': int(s.start_ns if s.count else 0)},
                       'duration': {'nanoseconds': int(s.end_ns - s.start_ns if s.count else 0)},
                       'message_count': int(s.count)} for s in splits],
            'custom_data': None,
            'ros_distro': 'jazzy',
        }
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False),
                       encoding='utf-8')
        os.replace(tmp, self.path / 'metadata.yaml')

    # -- writing --------------------------------------------------------------------
    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Write one serialised (CDR) message.

        Parameters
        ----------
        topic : str
            A topic declared with :meth:`add_topic`.
        timestamp_ns : int
            Receive time stamp [ns] (the bag's message time).
        data : bytes
            CDR-serialised message.

        Raises
        ------
        BagError
            Unknown topic or a closed writer.
        """
        if self.closed:
            raise BagError(f'bag {self.path} is closed')
        if topic not in self.topics:
            raise BagError(f'topic {topic} was not declared with add_topic')
        if self._writer is None:
            self._open_split()
        else:
            split = self.splits[-1]
            if split.count and (
                    (self.max_bag_size and self._split_bytes >= self.max_bag_size)
                    or (self.max_bag_duration_ns
                        and timestamp_ns - split.start_ns >= self.max_bag_duration_ns)):
                self._close_split()
                self._open_split()
        self._writer.write(self._conns[topic], int(timestamp_ns), data)
        split = self.splits[-1]
        split.count += 1
        split.start_ns = min(split.start_ns, int(timestamp_ns))
        split.end_ns = max(split.end_ns, int(timestamp_ns))
        split.topic_counts[topic] = split.topic_counts.get(topic, 0) + 1
        self.topics[topic].count += 1
        self._split_bytes += len(data) + 40
        if self.flush_period and time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Make everything written so far durable in the current file (best effort)."""
        self._last_flush = time.monotonic()
        storage = getattr(self._writer, 'storage', None) if self._writer is not None else None
        if storage is None:
            return
        # rosbags keeps these internals; guarded so a future version degrades gracefully
        chunk = getattr(storage, 'chunk', None)
        if chunk is not None and hasattr(storage, 'close_chunk') and chunk.bio.tell():
            storage.close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()
            try:                 # to the disk, not only the OS: survives a power loss too
                os.fsync(bio.fileno())
            except (OSError, AttributeError, ValueError):
                pass
        conn = getattr(storage, 'conn', None)
        if conn is not None:
            conn.commit()

    @property
    def message_count(self) -> int:
        """Messages written so far [-]."""
        return sum(t.count for t in self.topics.values())

    def close(self) -> None:
        """Finish the current file and write ``metadata.yaml`` (idempotent).

        A bag without any message still gets one (empty) file and its metadata, so that
        it opens as a valid bag.
        """
        if self.closed:
            return
        if self._writer is None and not self.splits:
            self._open_split()
        self._close_split()
        self.closed = True

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------
def _reason(err: BaseException, limit: int = 300) -> str:
    text = ' '.join(str(a) for a in getattr(err, 'args', ()) if a is not None) or type(err).__name__
    text = ' '.join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + '...'


#: Schema encodings rosbags 0.11.9 maps to a definition format. rosbag2 writes ``unknown``
#: (with an empty text) when it found no definition; rosbags would refuse the whole file.
_MCAP_ENCODINGS = frozenset({'ros2msg', 'ros2idl', 'omgidl', ''})
RECOVER_CMD = 'python3 -m flap_force_control.bagio recover'


def _tolerate_unknown_schema_encodings() -> None:
    """Read an mcap schema of an unknown encoding as 'no definition' (guarded patch)."""
    from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat
    from rosbags.rosbag2 import storage_mcap

    orig = getattr(storage_mcap, 'get_msgdef', None)
    if orig is None or getattr(orig, 'flap_force_tolerant', False):
        return

    def get_msgdef(schema):
        if schema is not None and getattr(schema, 'encoding', '') not in _MCAP_ENCODINGS:
            return MessageDefinition(MessageDefinitionFormat.NONE, '')
        return orig(schema)

    get_msgdef.flap_force_tolerant = True
    storage_mcap.get_msgdef = get_msgdef


def is_service_event(topic: str, msgtype: str) -> bool:
    """Return True for a service-event channel (``*/_service_event``, type ``*/srv/*_Event``)."""
    return topic.endswith('/_service_event') or ('/srv/' in msgtype and msgtype.endswith('_Event'))


def _type_names(node) -> Iterable[str]:
    """Names of the message types a rosbags field definition refers to."""
    from rosbags.interfaces import Nodetype

    if isinstance(node, (tuple, list)):
        if len(node) == 2 and node[0] == Nodetype.NAME and isinstance(node[1], str):
            yield node[1]
        else:
            for x in node:
                yield from _type_names(x)


class _DecodeProblem(Exception):
    pass


def _lazy_reader_class():
    from rosbags.highlevel import AnyReader
    from rosbags.highlevel.anyreader import AnyReaderError
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.serde import SerdeError
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    class LazyReader(AnyReader):
        """``AnyReader`` that parses a type's definition only when that type is decoded.

        ``AnyReader.open`` parses the definition of every channel, so one channel whose
        definition rosbags cannot parse (a service event of ``ros2 bag record --all``, a type
        rosbag2 found no definition for) makes the whole bag unreadable. Here each message
        type gets its own type store, built on first use from the bag's definition of that
        type (or the default type store), and :meth:`decode_problem` names why a type cannot
        be decoded without touching the others.
        """

        def _open(self) -> None:
            assert self.stack
            for reader in self.readers:
                self.stack.enter_context(reader)
            self.connections = [y for x in self.readers for y in x.connections]
            self.typestore = get_typestore(Stores.EMPTY)
            self._stores: Dict[str, object] = {}
            self._problems: Dict[str, str] = {}

        def decode_problem(self, msgtype: str) -> Optional[str]:
            """None when ``msgtype`` decodes, else the reason (its definition is parsed once)."""
            if msgtype in self._stores:
                return None
            if msgtype not in self._problems:
                try:
                    self._stores[msgtype] = self._store_for(msgtype)
                    return None
                except _DecodeProblem as err:
                    self._problems[msgtype] = str(err)
                except Exception as err:  # rosbags parser/typesys errors
                    self._problems[msgtype] = ('its message definition does not parse: '
                                               f'{_reason(err, 160)}')
            return self._problems[msgtype]

        def _store_for(self, msgtype: str):
            conns = [c for c in self.connections if c.msgtype == msgtype]
            defs = [c for c in conns if c.msgdef.format != MessageDefinitionFormat.NONE]
            store = get_typestore(Stores.EMPTY)
            if defs:
                conn = defs[0]
                if conn.msgdef.format == MessageDefinitionFormat.MSG:
                    typs = get_types_from_msg(conn.msgdef.data, msgtype)
                else:
                    sep = '=' * 80 + '\n'
                    typs = {}
                    if conn.msgdef.data.startswith(f'{sep}IDL: '):
                        for part in conn.msgdef.data.split(sep)[1:]:
                            typs.update(get_types_from_idl(part.split('\n', 1)[1]))
                    else:
                        typs.update(get_types_from_idl(conn.msgdef.data))
                if msgtype not in typs:
                    raise _DecodeProblem(f'its message definition does not define {msgtype}')
                store.register(typs)
                digest = next((c.digest for c in defs if c.digest), '')
                if digest and self.is2 and digest.startswith('RIHS01_'):
                    have = store.hash_rihs01(msgtype)
                    if have != digest:
                        raise _DecodeProblem(f'type hash mismatch ({have} != {digest})')
            else:
                default = self.default_typestore
                if default is None or msgtype not in default.fielddefs:
                    raise _DecodeProblem('no message definition in the bag and the type is '
                                         'unknown to the type store')
                typs, todo = {}, [msgtype]
                while todo:
                    name = todo.pop()
                    if name in typs or name not in default.fielddefs:
                        continue
                    typs[name] = default.fielddefs[name]
                    todo.extend(_type_names(typs[name][1]))
                store.register(typs)
            store.get_msgdef(msgtype)   # build the deserialiser now: missing nested types fail
            return store

        def deserialize(self, rawdata, typ):
            problem = self.decode_problem(typ)
            if problem is not None:
                raise AnyReaderError(f'cannot decode {typ}: {problem}')
            store = self._stores[typ]
            try:
                return (store.deserialize_cdr(rawdata, typ) if self.is2
                        else store.deserialize_ros1(rawdata, typ))
            except SerdeError as err:
                raise AnyReaderError(*err.args) from None

    return LazyReader


def _bag_name(p: Path) -> str:
    return p.stem if p.is_file() else p.name


def recovery_hint(path, files: Optional[Sequence[Path]] = None) -> str:
    """One-sentence recovery advice for the storage files of ``path`` that look cut, or ''."""
    p = Path(path)
    if files is None:
        files = [p] if p.is_file() else list(bag_files(p))
    hints = []
    for f in files:
        why = _cut_reason(f)
        if why is None:
            continue
        out = p.parent / f'{f.stem}_recovered'
        if f.suffix == '.mcap':
            hints.append(f'{f.name} {why}: rebuild it with "{RECOVER_CMD} {f} {out}" (or the mcap '
                         f'CLI: "mcap recover {f} -o {out}.mcap")')
        else:
            hints.append(f'{f.name} {why}: copy its readable messages with '
                         f'"{RECOVER_CMD} {f} {out}"')
    return '; '.join(hints)


def _cut_reason(f: Path) -> Optional[str]:
    """Why storage file ``f`` looks cut (truncated, unfinished), or None."""
    try:
        size = f.stat().st_size
        with f.open('rb') as fh:
            head = fh.read(100)
            if f.suffix == '.mcap':
                if not head.startswith(_MAGIC):
                    return None
                fh.seek(max(0, size - len(_MAGIC)))
                return None if fh.read() == _MAGIC else 'is cut (no mcap footer)'
    except OSError:
        return None
    if f.suffix == '.db3' and head.startswith(b'SQLite format 3\x00') and len(head) >= 32:
        (page_size,) = struct.unpack_from('>H', head, 16)
        page_size = 65536 if page_size == 1 else page_size
        (pages,) = struct.unpack_from('>I', head, 28)
        if pages and size < page_size * pages:
            return f'is cut ({size} of {page_size * pages} bytes)'
    return None


def unfinished_files(path) -> List[Path]:
    """Storage files a killed recorder left in scratch directories ``<bag>/<bag>_<N>/``."""
    p = Path(path)
    if not p.is_dir():
        return []
    return sorted(f for d in p.glob(f'{p.name}_*') if d.is_dir()
                  for f in list(d.glob('*.mcap')) + list(d.glob('*.db3')))


#: Metadata versions rosbags 0.11.9 reads (1 with the legacy topic layout: see open_reader).
METADATA_VERSIONS = range(1, 10)


def read_metadata(p: Path) -> dict:
    """Read and check the ``rosbag2_bagfile_information`` of bag directory ``p``.

    Raises
    ------
    BagError
        One line naming the file and the problem: not UTF-8, not YAML, no bag information,
        a version this reader does not support.
    """
    meta = p / 'metadata.yaml'
    try:
        raw = meta.read_bytes()
    except OSError as err:
        raise BagError(f'{p}: cannot open bag: cannot read metadata.yaml: {_reason(err)}') from err
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as err:
        raise BagError(f'{p}: cannot open bag: metadata.yaml is not UTF-8 text (byte '
                       f'0x{raw[err.start]:02x} at offset {err.start})') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, 'problem_mark', None)
        where = f'line {mark.line + 1}, column {mark.column + 1}: ' if mark is not None else ''
        what = getattr(err, 'problem', None) or type(err).__name__
        raise BagError(f'{p}: cannot open bag: metadata.yaml is not valid YAML ({where}'
                       f'{" ".join(str(what).split())})') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{p}: cannot open bag: metadata.yaml has no rosbag2_bagfile_information '
                       'mapping')
    ver = info.get('version')
    if isinstance(ver, bool) or not isinstance(ver, int):
        raise BagError(f'{p}: cannot open bag: metadata.yaml has no integer version '
                       f'(got {ver!r})')
    if ver not in METADATA_VERSIONS:
        raise BagError(f'{p}: cannot open bag: metadata.yaml version {ver} is not supported '
                       f'(this reader, rosbags 0.11.9, reads versions {METADATA_VERSIONS[0]} to '
                       f'{METADATA_VERSIONS[-1]})')
    return info


def _legacy_topics(info: dict) -> bool:
    """Return True for the version-1 topic layout (``topic_and_type``) rosbags cannot read."""
    topics = info.get('topics_with_message_count') or []
    return any(isinstance(t, dict) and 'topic_metadata' not in t for t in topics)


def open_reader(path, typestore=None):
    """Open one bag for reading.

    Parameters
    ----------
    path : path-like
        A rosbag2 directory (with ``metadata.yaml``) or a bare ``.mcap`` / ``.db3`` file.
    typestore : rosbags Typestore, optional
        Fallback types for bags without embedded definitions (default
        :func:`make_typestore`, or plain Jazzy when the ``.msg`` files are not found).

    Returns
    -------
    rosbags.highlevel.AnyReader
        Opened (use as a context manager or call ``close()``). Message definitions are
        parsed lazily, per type, when a type is first decoded; ``decode_problem(msgtype)``
        names why a type cannot be decoded (None when it can).

    Raises
    ------
    BagError
        Missing path, not a bag, unreadable or corrupt bag (message names the cause and,
        for a cut storage file, the command that recovers it).
    """
    _tolerate_unknown_schema_encodings()
    LazyReader = _lazy_reader_class()

    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    if p.is_dir() and not (p / 'metadata.yaml').exists():
        files = sorted(list(p.glob('*.mcap')) + list(p.glob('*.db3')))
        unfinished = unfinished_files(p)
        if unfinished:
            f = unfinished[-1]
            hint = (f' (unfinished recording, recorder killed?: {f.relative_to(p.parent)}; '
                    f'rebuild it with "{RECOVER_CMD} {f} {p.parent / (f.stem + "_recovered")}")')
        elif files:
            hint = (f' (storage files present: {", ".join(f.name for f in files)}; open one of '
                    f'them directly, e.g. "analyze_bag {files[0]}", or regenerate metadata.yaml '
                    f'with "ros2 bag reindex {p}")')
        else:
            hint = ''
        raise BagError(f'{p}: not a rosbag2 bag: no metadata.yaml{hint}')
    if p.is_file() and p.suffix not in ('.mcap', '.db3'):
        raise BagError(f'{p}: not a rosbag2 bag: expected a bag directory or a .mcap/.db3 file')
    legacy = False
    if p.is_dir():
        info = read_metadata(p)
        legacy = _legacy_topics(info)
    if typestore is None:
        try:
            typestore = make_typestore()
        except BagError:
            from rosbags.typesys import Stores, get_typestore
            typestore = get_typestore(Stores.ROS2_JAZZY)

    def opened(paths):
        try:
            reader = LazyReader(paths, default_typestore=typestore)
            reader.open()
            return reader
        except Exception as err:  # rosbags raises several error types, plus struct/sqlite/yaml
            hint = recovery_hint(p, [x for x in paths if x.is_file()] or None)
            raise BagError(f'{p}: cannot open bag: {_reason(err)}'
                           + (f'; {hint}' if hint else '')) from err

    if legacy:
        # version 1 listed topics as topic_and_type, which rosbags does not read: the
        # storage files describe their topics themselves
        files = [p / Path(str(f)).name for f in info.get('relative_file_paths') or []]
        missing = [f.name for f in files if not f.exists()]
        if missing or not files:
            raise BagError(f'{p}: cannot open bag: storage file(s) listed in metadata.yaml '
                           f'missing: {", ".join(missing) or "(none listed)"}')
        return opened(files)
    reader = opened([p])
    if p.is_dir() and not _storage_matches_metadata(reader):
        # rosbags pairs the storage's connections with metadata.yaml's by topic, type AND
        # QoS; bags whose metadata.yaml QoS differ from the storage's (seen in bags of
        # older ROS 2 releases) would then read as empty. Read the storage files directly.
        reader.close()
        files = [p / f for f in _relative_files(p)] or list(bag_files(p))
        reader = opened(files)
    return reader


def _relative_files(p: Path) -> List[str]:
    try:
        info = yaml.safe_load((p / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        return [str(f) for f in info.get('relative_file_paths') or []]
    except Exception:
        return []


def _storage_matches_metadata(reader) -> bool:
    """Return True when every storage connection pairs with a metadata.yaml connection."""
    try:
        for r in reader.readers:
            st = r.storage
            dir_conns = getattr(st, 'connections', [])
            for s in getattr(st, 'storages', []):
                for x in s.connections:
                    if not any(y.topic == x.topic and y.msgtype == x.msgtype and y.ext == x.ext
                               for y in dir_conns):
                        return False
    except Exception:   # rosbags internals changed: trust the directory reader
        return True
    return True


def find_topic(reader, name: str, namespace: str = '') -> Optional[str]:
    """Return the bag topic that matches a contract topic name.

    ``name`` relative (``force``) resolves to ``<namespace>/force``; if that topic is
    absent and exactly one topic ends in ``/force``, that one (any namespace). Absolute
    names (``/diagnostics``) match only themselves.

    Returns
    -------
    str or None
        The topic name in the bag, or None.
    """
    topics = set(reader.topics)
    if name.startswith('/'):
        return name if name in topics else None
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    full = f'{ns}/{name}'
    if full in topics:
        return full
    cands = [t for t in topics if t.endswith('/' + name)]
    return cands[0] if len(cands) == 1 else None


# --------------------------------------------------------------------------------------
# recovery of an mcap file without summary/footer
# --------------------------------------------------------------------------------------
_MAGIC = b'\x89MCAP0\r\n'


def _iter_records(buf: bytes, pos: int, cut_chunk: bool = False):
    """Yield (opcode, body) of the complete records in ``buf`` from ``pos``.

    With ``cut_chunk``, a trailing chunk record that is cut is yielded too, with the body
    that is left (its complete inner records are still readable when it is uncompressed).
    """
    n = len(buf)
    while pos + 9 <= n:
        op = buf[pos]
        (length,) = struct.unpack_from('<Q', buf, pos + 1)
        end = pos + 9 + length
        if end > n:
            if cut_chunk and op == 0x06:
                yield op, buf[pos + 9:n]
            return
        yield op, buf[pos + 9:end]
        pos = end


def _str(b: bytes, pos: int):
    (ln,) = struct.unpack_from('<I', b, pos)
    return b[pos + 4:pos + 4 + ln].decode('utf-8'), pos + 4 + ln


def recover_mcap(src, dst, typestore=None) -> int:
    """Rebuild a readable bag from an mcap file without summary (a killed recorder).

    Reads every complete record (schemas, channels and messages, inside uncompressed or
    zstd chunks or at top level) and writes them with their original receive time
    stamps into a new bag ``dst`` (mcap). Of a cut trailing chunk the complete messages are
    kept when it is uncompressed (the recorder's chunks are); a cut record is lost.

    Parameters
    ----------
    src : path-like
        The damaged ``.mcap`` file.
    dst : path-like
        Bag directory to create.
    typestore : rosbags Typestore, optional
        Used only to compute RIHS01 hashes of the recovered definitions; default Jazzy.

    Returns
    -------
    int
        Number of messages recovered.

    Raises
    ------
    BagError
        ``src`` is not an mcap file.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    buf = Path(src).read_bytes()
    if not buf.startswith(_MAGIC):
        raise BagError(f'{src}: not an mcap file (bad magic)')
    store = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
    schemas: Dict[int, tuple] = {}
    channels: Dict[int, tuple] = {}
    conns: Dict[int, object] = {}
    count = 0
    with Writer(Path(dst), version=9, storage_plugin=StoragePlugin.MCAP) as writer:

        def handle(op: int, body: bytes) -> None:
            nonlocal count
            if op == 0x03:
                (sid,) = struct.unpack_from('<H', body, 0)
                name, p = _str(body, 2)
                enc, p = _str(body, p)
                (ln,) = struct.unpack_from('<I', body, p)
                schemas[sid] = (name, enc, body[p + 4:p + 4 + ln].decode('utf-8'))
            elif op == 0x04:
                cid, sid = struct.unpack_from('<HH', body, 0)
                topic, p = _str(body, 4)
                channels[cid] = (topic, sid)
            elif op == 0x05:
                (cid,) = struct.unpack_from('<H', body, 0)
                (log_time,) = struct.unpack_from('<Q', body, 6)
                if cid not in conns:
                    topic, sid = channels[cid]
                    name, enc, text = schemas[sid]
                    if enc == 'ros2msg':
                        store.register(get_types_from_msg(text, name))
                    conns[cid] = writer.add_connection(topic, name, msgdef=text,
                                                       rihs01=store.hash_rihs01(name))
                writer.write(conns[cid], log_time, body[22:])
                count += 1
            elif op == 0x06:
                p = 8 + 8 + 8 + 4
                comp, p = _str(body, p)
                (ln,) = struct.unpack_from('<Q', body, p)
                data = body[p + 8:p + 8 + ln]
                if comp == 'zstd':
                    try:
                        from compression import zstd  # Python >= 3.14
                    except ImportError:
                        from backports import zstd
                    try:
                        data = zstd.decompress(data)
                    except Exception:   # a cut compressed chunk: lost
                        return
                elif comp:
                    return
                for op2, body2 in _iter_records(data, 0):
                    handle(op2, body2)

        header_end = len(_MAGIC)
        for op, body in _iter_records(buf, header_end, cut_chunk=True):
            if op == 0x02:   # footer: file was complete after all
                break
            handle(op, body)
    return count


def recover_sqlite(src, dst, typestore=None) -> int:
    """Copy the readable messages of a cut or damaged ``.db3`` file into a new bag.

    The file is copied (with its ``-journal``, so sqlite rolls back a half-finished
    transaction) and read in id order until the first unreadable row; topics, types and
    definitions come from the file (or the default type store for files without
    definitions). The new bag ``dst`` is mcap, with the original receive time stamps.

    Parameters
    ----------
    src : path-like
        The damaged ``.db3`` file.
    dst : path-like
        Bag directory to create.
    typestore : rosbags Typestore, optional
        For types without a definition in the file; default :func:`make_typestore`.

    Returns
    -------
    int
        Number of messages recovered.

    Raises
    ------
    BagError
        ``src`` is not an sqlite3 file, or its topics table cannot be read.
    """
    import sqlite3
    import tempfile

    from rosbags.rosbag2 import StoragePlugin, Writer

    src = Path(src)
    with src.open('rb') as fh:
        if fh.read(16) != b'SQLite format 3\x00':
            raise BagError(f'{src}: not an sqlite3 file (bad header)')
    if typestore is None:
        try:
            typestore = make_typestore()
        except BagError:
            from rosbags.typesys import Stores, get_typestore
            typestore = get_typestore(Stores.ROS2_JAZZY)
    count = 0
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / src.name
        shutil.copy(src, copy)
        _fit_sqlite_header(copy)
        journal = src.with_name(src.name + '-journal')
        if journal.exists():
            shutil.copy(journal, copy.with_name(copy.name + '-journal'))
        conn = sqlite3.connect(str(copy))
        try:
            try:
                topics = conn.execute('SELECT id, name, type FROM topics').fetchall()
            except sqlite3.Error as err:
                raise BagError(f'{src}: cannot read the topics table: {_reason(err)}') from err
            defs = {}
            try:
                for name, enc, text, digest in conn.execute(
                        'SELECT topic_type, encoding, encoded_message_definition, '
                        'type_description_hash FROM message_definitions'):
                    if enc == 'ros2msg' and text:
                        defs[name] = (text, digest)
            except sqlite3.Error:
                pass   # older schema without definitions
            with Writer(Path(dst), version=9, storage_plugin=StoragePlugin.MCAP) as writer:
                conns = {}
                for tid, name, msgtype in topics:
                    if msgtype in defs:
                        text, digest = defs[msgtype]
                        conns[tid] = writer.add_connection(name, msgtype, msgdef=text,
                                                           rihs01=digest or None)
                    elif msgtype in typestore.fielddefs:
                        conns[tid] = writer.add_connection(name, msgtype, typestore=typestore)
                last = 0
                cur = conn.execute('SELECT id, topic_id, timestamp, data FROM messages '
                                   'WHERE id > ? ORDER BY id', (last,))
                try:
                    for mid, tid, stamp, data in cur:
                        last = mid
                        if tid in conns:
                            writer.write(conns[tid], int(stamp), bytes(data))
                            count += 1
                except sqlite3.DatabaseError:
                    pass   # the first unreadable page: everything after it is lost
        finally:
            conn.close()
    return count


def _fit_sqlite_header(f: Path) -> None:
    """Make the page count in a cut sqlite file's header match the pages it still has.

    sqlite trusts the header's count and reports a cut file as malformed at the first
    query; with the count fitted, the pages that are left read normally.
    """
    with f.open('r+b') as fh:
        head = fh.read(100)
        if len(head) < 100:
            return
        (page_size,) = struct.unpack_from('>H', head, 16)
        page_size = 65536 if page_size == 1 else page_size
        (pages,) = struct.unpack_from('>I', head, 28)
        size = f.stat().st_size
        have = size // page_size
        if page_size and have and pages > have:
            fh.truncate(have * page_size)
            fh.seek(28)
            fh.write(struct.pack('>I', have))


def recover(src, dst, typestore=None) -> int:
    """Rebuild a readable bag ``dst`` from a cut ``.mcap`` or ``.db3`` file (see the two)."""
    if Path(src).suffix == '.db3':
        return recover_sqlite(src, dst, typestore)
    return recover_mcap(src, dst, typestore)


def bag_files(path) -> Iterable[Path]:
    """Storage files of a bag directory (``.mcap``/``.db3``), sorted by name."""
    p = Path(path)
    return sorted(list(p.glob('*.mcap')) + list(p.glob('*.db3')))


def main(argv=None) -> int:
    """``python3 -m flap_force_control.bagio recover SRC.mcap DST_BAG``: rebuild a bag.

    Returns the exit status: 0 on success, 2 on bad input (one line on stderr).
    """
    import argparse
    import sys

    p = argparse.ArgumentParser(prog='python3 -m flap_force_control.bagio',
                                description='rosbag2 helpers of flap-force')
    sub = p.add_subparsers(dest='cmd', required=True)
    rec = sub.add_parser('recover', help='rebuild a bag from a cut .mcap (no summary/footer, a '
                         'killed recorder) or .db3 file')
    rec.add_argument('src', help='damaged .mcap or .db3 file')
    rec.add_argument('dst', help='bag directory to create')
    args = p.parse_args(argv)
    try:
        n = recover(args.src, args.dst)
    except (BagError, OSError) as err:
        print(f'bagio: {" ".join(str(err).split())}', file=sys.stderr)
        return 2
    except Exception as err:  # rosbags writer errors (dst exists, bad definitions)
        print(f'bagio: cannot recover {args.src}: {" ".join(str(err).split())}', file=sys.stderr)
        return 2
    if n == 0:
        print(f'bagio: nothing recoverable in {args.src}: no complete message (an empty bag was '
              f'written to {args.dst})', file=sys.stderr)
        return 2
    print(f'recovered {n} message(s) into {args.dst}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
