"""NatNet model definitions (MODELDEF): marker sets, rigid bodies, skeletons, as bytes.

Part of :mod:`drivers.protocol.natnet`, which re-exports everything here; the per-version
layout is in that module's docstring.
"""

from dataclasses import dataclass

from drivers.errors import ProtocolError
from drivers.protocol.natnet_base import (
    _I32,
    _RB_DESCRIPTION,
    _VEC3,
    MessageId,
    NatNetVersion,
    _cstring,
    _expect_size,
    _frame_version,
    _has_sizes,
    _pack,
    _read_count,
    _read_size,
    _Reader,
    _sized_reader,
    pack_message,
)

# ---------------------------------------------------------------------------------------------
# Model definitions


@dataclass(frozen=True)
class MarkerDescription:
    """A marker of a rigid body's definition: offset [m, body frame], active label, name."""

    offset: tuple[float, float, float]
    active_label: int
    name: str = ""


@dataclass(frozen=True)
class RigidBodyDescription:
    """A rigid body's definition: its streaming name and id, parent, offset [m], markers."""

    name: str
    id: int
    parent_id: int = -1
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    markers: tuple[MarkerDescription, ...] = ()


@dataclass(frozen=True)
class MarkerSetDescription:
    """A marker set's definition: name and marker names."""

    name: str
    marker_names: tuple[str, ...] = ()


@dataclass(frozen=True)
class SkeletonDescription:
    """A skeleton's definition: name, id and bones (rigid-body descriptions)."""

    name: str
    id: int
    bones: tuple[RigidBodyDescription, ...] = ()


@dataclass(frozen=True)
class OpaqueDataset:
    """A dataset kept as its bytes, unread: from NatNet 4.1 every kind but rigid bodies (1).

    Packing one needs NatNet ≥ 4.1 (its size prefix is what lets a reader skip it).
    """

    kind: int
    payload: bytes


Dataset = MarkerSetDescription | RigidBodyDescription | SkeletonDescription | OpaqueDataset
_KIND = {MarkerSetDescription: 0, RigidBodyDescription: 1, SkeletonDescription: 2}


@dataclass(frozen=True)
class ModelDefinitions:
    """MODELDEF: the datasets in the order the server sent them."""

    datasets: tuple[Dataset, ...] = ()

    @property
    def rigid_bodies(self) -> tuple[RigidBodyDescription, ...]:
        """The top-level rigid-body definitions (skeleton bones excluded)."""
        return tuple(d for d in self.datasets if isinstance(d, RigidBodyDescription))

    def rigid_body_ids(self) -> dict[str, int]:
        """Streaming id of each top-level rigid body, by name."""
        return {body.name: body.id for body in self.rigid_bodies}


def pack_model_definitions(models: ModelDefinitions, version: NatNetVersion) -> bytes:
    """MODELDEF for the given bitstream version."""
    version = _frame_version(version)
    parts = [_I32.pack(len(models.datasets))]
    for dataset in models.datasets:
        if isinstance(dataset, OpaqueDataset):
            if not _has_sizes(version) or dataset.kind == _KIND[RigidBodyDescription]:
                raise ProtocolError(
                    f"opaque dataset kind {dataset.kind}: needs NatNet ≥ 4.1 and a kind other "
                    "than 1 (rigid bodies are RigidBodyDescription)"
                )
            kind, body = dataset.kind, bytes(dataset.payload)
        elif type(dataset) in _KIND:
            kind, body = _KIND[type(dataset)], _pack_dataset(dataset, version)
        else:
            raise ProtocolError(f"not a NatNet dataset: {type(dataset).__name__}")
        parts.append(_pack(_I32, kind))
        if _has_sizes(version):
            parts.append(_I32.pack(len(body)))
        parts.append(body)
    return pack_message(MessageId.MODELDEF, b"".join(parts))


def parse_model_definitions(payload: bytes, version: NatNetVersion) -> ModelDefinitions:
    """A MODELDEF payload encoded with the given bitstream version.

    Before 4.1 only marker sets, rigid bodies and skeletons can be read (other kinds have no
    size prefix to skip them by). From 4.1 only rigid-body datasets are read, each of which
    must fill exactly its announced size; every other dataset is kept unread as an
    :class:`OpaqueDataset`.
    """
    version = _frame_version(version)
    sized = _has_sizes(version)
    reader = _Reader(payload, "NatNet MODELDEF")
    count = _read_count(reader, "dataset count", 8 if sized else 4)
    datasets = []
    for index in range(count):
        (kind,) = reader.unpack(_I32)
        if not sized:
            if kind not in _KIND.values():
                raise ProtocolError(f"NatNet MODELDEF: cannot skip dataset kind {kind} before 4.1")
            datasets.append(_read_dataset(reader, kind, version))
            continue
        what = f"MODELDEF dataset {index} (kind {kind})"
        size = _read_size(reader, 0, what)
        if kind != _KIND[RigidBodyDescription]:
            datasets.append(OpaqueDataset(kind, reader.take(size)))
            continue
        body = _sized_reader(reader, size, what)
        datasets.append(_read_rigid_body_description(body, version))
        _expect_size(body, size, what)
    reader.expect_end()
    return ModelDefinitions(tuple(datasets))


def _pack_dataset(dataset: Dataset, version: NatNetVersion) -> bytes:
    if isinstance(dataset, MarkerSetDescription):
        names = b"".join(_cstring(n, "marker name") for n in dataset.marker_names)
        return (
            _cstring(dataset.name, "marker set name") + _I32.pack(len(dataset.marker_names)) + names
        )
    if isinstance(dataset, SkeletonDescription):
        bones = b"".join(_pack_rigid_body_description(b, version) for b in dataset.bones)
        head = _cstring(dataset.name, "skeleton name") + _pack(_I32, dataset.id)
        return head + _I32.pack(len(dataset.bones)) + bones
    return _pack_rigid_body_description(dataset, version)


def _pack_rigid_body_description(body: RigidBodyDescription, version: NatNetVersion) -> bytes:
    parts = [
        _cstring(body.name, "rigid body name"),
        _pack(_RB_DESCRIPTION, body.id, body.parent_id, *body.offset),
        _I32.pack(len(body.markers)),
    ]
    parts += [_pack(_VEC3, *marker.offset) for marker in body.markers]
    parts += [_pack(_I32, marker.active_label) for marker in body.markers]
    if version.major >= 4:
        parts += [_cstring(marker.name, "marker name") for marker in body.markers]
    elif any(marker.name for marker in body.markers):
        raise ProtocolError(f"marker names need NatNet ≥ 4.0, not {version}")
    return b"".join(parts)


def _read_dataset(reader: _Reader, kind: int, version: NatNetVersion) -> Dataset:
    if kind == 0:
        name = reader.cstring("marker set name")
        count = _read_count(reader, "marker name count", 1)
        return MarkerSetDescription(
            name, tuple(reader.cstring("marker name") for _ in range(count))
        )
    if kind == 2:
        name = reader.cstring("skeleton name")
        (skeleton_id,) = reader.unpack(_I32)
        count = _read_count(reader, "bone count", _RB_DESCRIPTION.size + 5)
        bones = tuple(_read_rigid_body_description(reader, version) for _ in range(count))
        return SkeletonDescription(name, skeleton_id, bones)
    return _read_rigid_body_description(reader, version)


def _read_rigid_body_description(reader: _Reader, version: NatNetVersion) -> RigidBodyDescription:
    name = reader.cstring("rigid body name")
    body_id, parent_id, *offset = reader.finite(_RB_DESCRIPTION, "rigid body offset")
    count = _read_count(reader, "marker count", 16 + (version.major >= 4))
    offsets = [reader.finite(_VEC3, "marker offset") for _ in range(count)]
    labels = [reader.unpack(_I32)[0] for _ in range(count)]
    names = [reader.cstring("marker name") if version.major >= 4 else "" for _ in labels]
    markers = tuple(
        MarkerDescription(o, lab, n) for o, lab, n in zip(offsets, labels, names, strict=True)
    )
    return RigidBodyDescription(name, body_id, parent_id, tuple(offset), markers)
