"""Which files a robot may make the viewer read: meshes and textures inside the allowed roots.

A URDF is untrusted input, and the viewer copies the files it names into ``replay.html`` (a
file people share) and sends them to the live viewer's clients. What reads which file, in
the installed versions (meshcat 0.3.2, Pinocchio's ``pinocchio.visualize.MeshcatVisualizer``,
read from their sources), for every object of the visual **and** the collision model:

- Pinocchio's ``buildGeomFromUrdf`` resolves each ``<mesh filename>`` (``package://`` and
  ``model://`` against the package directories, then ``ROS_PACKAGE_PATH``; a relative path
  against the package directories; ``file://`` and absolute paths as written) and loads the
  file with assimp into a coal BVH; assimp also reads what the format references (an OBJ's
  ``mtllib``, a glTF's buffers ...).
- ``MeshcatVisualizer.loadMeshFromFile`` then reads ``GeometryObject.meshPath`` itself:
  ``.stl`` → ``meshcat.geometry.StlMeshGeometry.from_file`` (the bytes), ``.obj`` →
  ``ObjMeshGeometry.from_file`` (the text; meshcat 0.3.2 sends no ``resources`` for it and
  three.js' ``OBJLoader`` does not follow ``mtllib``), ``.dae`` → Pinocchio's own
  ``DaeMeshGeometry``: the text, plus every ``<init_from>`` under ``<library_images>``
  (absolute, or relative to the ``.dae``'s folder) read and embedded base64 in the
  command's ``resources``. Any other format is sent as the triangles assimp loaded.

So every file a robot names must resolve inside the **allowed roots** — the URDF's folder,
the ``package_dirs`` and the example-robot-data tree — after symbolic links are followed,
and be a regular file; a mesh must be STL, COLLADA, OBJ or PLY (formats whose references we
check: assimp's other importers follow references we do not), and its texture references
(DAE ``init_from``, OBJ ``mtllib`` and the ``map_*`` lines of those ``.mtl`` files) obey
the same rule. Files are also **type-checked by their content**, not their name: a mesh must
be what its suffix says (a binary or ASCII STL, a UTF-8 COLLADA document, OBJ or PLY text), a
material library MTL text, and a texture an image (PNG, JPEG, GIF, BMP, TIFF, WebP, DDS,
KTX), so that a file renamed ``secret.stl`` or referenced as a texture is refused. COLLADA is
parsed with entities, DTDs and network access off, whatever its declared encoding
(:mod:`constrained_control._xml`); a DOCTYPE is refused. :func:`check_urdf_meshes` applies
all this to a URDF's references when the robot is loaded, :func:`check_geometry_model` to
the ``GeometryModel`` Pinocchio built (the paths the viewer will actually open), before
anything is drawn. A refusal is one
:class:`~constrained_control.errors.UnsafeMeshPath` naming the file.
"""

from __future__ import annotations

import functools
import os
import re
import stat
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from urllib.parse import unquote

import pinocchio as pin

from . import _xml
from .errors import ECHO_LIMIT, RobotLoadError, UnsafeMeshPath, echo, echo_path

#: Mesh formats a robot may use (lower-case suffixes): the viewer's own three and PLY.
MESH_SUFFIXES = (".stl", ".dae", ".obj", ".ply")

#: Largest mesh or texture file [bytes] a robot may embed in a replay.
MAX_MESH_BYTES = 100_000_000

#: Image formats a texture may have, by their first bytes (README "Errors").
IMAGE_FORMATS = ("PNG", "JPEG", "GIF", "BMP", "TIFF", "WebP", "DDS", "KTX")
_BMP_HEADERS = {12, 16, 40, 52, 56, 64, 108, 124}
_STL_WORDS = frozenset({"solid", "facet", "outer", "vertex", "endloop", "endfacet", "endsolid"})
_OBJ_WORDS = frozenset(
    [
        "v",
        "vt",
        "vn",
        "vp",
        "f",
        "l",
        "p",
        "o",
        "g",
        "s",
        "usemtl",
        "mtllib",
        "cstype",
        "deg",
        "bmat",
        "step",
        "curv",
        "curv2",
        "surf",
        "parm",
        "trim",
        "hole",
        "scrv",
        "sp",
        "end",
        "con",
        "mg",
        "bevel",
        "c_interp",
        "d_interp",
        "lod",
        "shadow_obj",
        "trace_obj",
        "ctech",
        "stech",
        "maplib",
        "usemap",
    ]
)
_MTL_WORDS = frozenset(
    [
        "newmtl",
        "ka",
        "kd",
        "ks",
        "ke",
        "ns",
        "ni",
        "d",
        "tr",
        "tf",
        "illum",
        "sharpness",
        "bump",
        "disp",
        "decal",
        "refl",
        "norm",
        "pr",
        "pm",
        "ps",
        "pc",
        "pcr",
        "aniso",
        "anisor",
    ]
)
#: .mtl statements whose last argument is a file (texture maps, bump/displacement/reflection).
_MTL_MAPS = re.compile(
    r"^\s*(map_\w+|bump|disp|decal|refl|norm)\s+(.+?)\s*$", re.IGNORECASE | re.MULTILINE
)
_MTLLIB = re.compile(r"^\s*mtllib\s+(.+?)\s*$", re.MULTILINE)


def allowed_roots(folders: Iterable[str | Path]) -> tuple[Path, ...]:
    """The folders a robot may read files from, symbolic links resolved.

    Args:
        folders: The URDF's folder and the package directories, in search order.

    Returns:
        Those folders, and the example-robot-data ``robots`` tree (when installed). The
        package directory that holds example-robot-data (its ``share`` folder, needed for
        ``package://example-robot-data/...``) is narrowed to that tree.
    """
    erd = _example_robots_root()
    share = erd.parent.parent if erd is not None else None
    roots: list[Path] = []
    for folder in folders:
        real = Path(os.path.realpath(folder))
        if share is not None and real == share:
            continue
        if real not in roots:
            roots.append(real)
    if erd is not None and erd not in roots:
        roots.append(erd)
    return tuple(roots)


@functools.cache
def _example_robots_root() -> Path | None:
    """example-robot-data's ``robots`` folder, symbolic links resolved (None if absent)."""
    from .robot import example_robots_dir

    try:
        return Path(os.path.realpath(example_robots_dir()))
    except RobotLoadError:
        return None


def resolve_reference(reference: str, search_dirs: Sequence[str | Path]) -> Path | None:
    """Where Pinocchio's ``retrieveResourcePath`` takes a URDF ``filename`` (or None if no
    candidate exists in ``search_dirs``).

    ``package://`` and ``model://``: the first ``dir/rest`` that exists; ``file://``: the
    rest as written; an absolute path as written; a relative one: the first ``dir/path``
    that exists. (Pinocchio then tries ``ROS_PACKAGE_PATH``; whatever it finds there is
    checked in the built ``GeometryModel``.)
    """
    scheme, sep, rest = reference.partition("://")
    if sep:
        if scheme == "file":
            return Path(rest)
        if scheme not in ("package", "model"):
            return None  # Pinocchio refuses other schemes itself
        candidates = [f"{d}/{rest}" for d in search_dirs]
    elif os.path.isabs(reference):
        return Path(reference)
    else:
        candidates = [f"{d}/{reference}" for d in search_dirs]
    for cand in candidates:
        if _exists(cand):
            return Path(cand)
    return None


def _exists(path: str | Path) -> bool:
    try:
        return os.path.exists(path)
    except (OSError, ValueError):  # too long, embedded NUL: nothing Pinocchio can open
        return False


def _inside(real: Path, roots: Sequence[Path]) -> bool:
    return any(real == root or real.is_relative_to(root) for root in roots)


def check_file(
    reference: str,
    candidate: str | Path,
    *,
    referrer: str | Path,
    roots: Sequence[Path],
    urdf: str,
    what: str,
    suffixes: Sequence[str] | None = None,
    content: str | None = None,
) -> Path | None:
    """Check that a file a robot names may be read.

    Args:
        reference: The reference as written (for the message).
        candidate: Where it resolves to, before following symbolic links.
        referrer: The file holding the reference (URDF or mesh file).
        roots: The allowed roots (see :func:`allowed_roots`).
        urdf: The URDF (for the message).
        what: ``"mesh"`` or ``"texture"``.
        suffixes: Allowed lower-case suffixes (None: any).
        content: What its bytes must be: ``"mesh"`` (what its suffix says), ``"image"``
            (one of :data:`IMAGE_FORMATS`) or ``"material"`` (MTL text); None: ``"mesh"`` for
            a mesh, ``"image"`` for a texture.

    Returns:
        The resolved file, or None when nothing exists there (nothing can be read).

    Raises:
        UnsafeMeshPath: It resolves outside ``roots``, is not a regular file, is larger
            than :data:`MAX_MESH_BYTES`, (a mesh) is not of an allowed format, or its content
            is not what it must be.
    """
    if not _exists(candidate):
        return None
    real = Path(os.path.realpath(candidate))
    shown_roots = [str(r) for r in roots]

    def refuse(problem: str) -> UnsafeMeshPath:
        return UnsafeMeshPath(
            urdf,
            reference,
            str(real),
            str(referrer),
            shown_roots,
            f"{what} {echo(reference)} in {echo_path(Path(referrer).name)} {problem}",
        )

    if not _inside(real, roots):
        return_roots = "; ".join(echo_path(r, ECHO_LIMIT // 2) for r in roots[:4])
        raise refuse(
            f"resolves to {echo_path(real)}, outside the folders a robot may read "
            f"({return_roots}); copy the file into the robot's folder or add its folder "
            "to [robot] package_dirs"
        )
    try:
        info = real.stat()
    except OSError as exc:
        raise refuse(f"cannot be read ({exc.strerror})") from exc
    if not stat.S_ISREG(info.st_mode):
        raise refuse(f"resolves to {echo_path(real)}, which is not a regular file")
    if info.st_size > MAX_MESH_BYTES:
        raise refuse(
            f"is {info.st_size} bytes, more than the {MAX_MESH_BYTES} a replay may embed; "
            "simplify the mesh"
        )
    if suffixes is not None and Path(str(candidate)).suffix.lower() not in suffixes:
        raise refuse(
            f"is not one of the mesh formats {', '.join(suffixes)} (the viewer cannot "
            "check the files other formats reference); convert it"
        )
    kind = content or ("mesh" if what == "mesh" else "image")
    problem = content_problem(real, Path(str(candidate)).suffix.lower(), kind)
    if problem is not None:
        raise refuse(problem)
    return real


def content_problem(path: Path, suffix: str, kind: str) -> str | None:
    """Why a file's bytes are not a ``kind`` (``"mesh"`` of ``suffix``, ``"image"`` or
    ``"material"``), or None when they are. A COLLADA mesh is checked where it is parsed
    (:func:`texture_references`)."""
    try:
        with path.open("rb") as handle:
            data = handle.read(MAX_MESH_BYTES)
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if kind == "image":
        if _image_format(data) is None:
            return (
                f"is not an image by its content (a texture must be one of "
                f"{', '.join(IMAGE_FORMATS)}); convert it"
            )
        return None
    if kind == "material":
        return None if _is_text_of(data, _MTL_WORDS, prefix="map_") else _not_a("an MTL file")
    if suffix == ".stl":
        return None if _is_stl(data) else _not_a("an STL file (binary or ASCII)")
    if suffix == ".obj":
        return None if _is_text_of(data, _OBJ_WORDS, needs="v") else _not_a("an OBJ file")
    if suffix == ".ply":
        head = data[:65536]
        ok = head.startswith((b"ply\n", b"ply\r\n")) and b"end_header" in head
        return None if ok else _not_a("a PLY file")
    return None


def _not_a(what: str) -> str:
    return f"is not {what} by its content; export the mesh again"


def _image_format(data: bytes) -> str | None:
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "PNG"
    if data.startswith(b"\xff\xd8\xff"):
        return "JPEG"
    if data.startswith((b"GIF87a", b"GIF89a")):
        return "GIF"
    if (
        data.startswith(b"BM")
        and len(data) >= 18
        and data[6:10] == b"\x00\x00\x00\x00"
        and int.from_bytes(data[14:18], "little") in _BMP_HEADERS
    ):
        return "BMP"
    if data.startswith((b"II*\x00", b"MM\x00*")):
        return "TIFF"
    if data.startswith(b"RIFF") and data[8:12] == b"WEBP":
        return "WebP"
    if data.startswith(b"DDS "):
        return "DDS"
    if data.startswith(b"\xabKTX"):
        return "KTX"
    return None


def _is_stl(data: bytes) -> bool:
    if len(data) >= 84 and len(data) == 84 + 50 * int.from_bytes(data[80:84], "little"):
        return True  # binary: 80-byte header, triangle count, 50 bytes a triangle
    return _is_text_of(data, _STL_WORDS, needs="solid")


def _is_text_of(
    data: bytes, words: frozenset[str], *, needs: str | None = None, prefix: str | None = None
) -> bool:
    """Whether ``data`` is text whose every statement (first word of a line that is not
    blank or a comment) is one of ``words`` (case-insensitive; or starts with ``prefix``)."""
    if b"\x00" in data:
        return False
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    seen = False
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        word = stripped.split(None, 1)[0].lower()
        if word not in words and not (prefix is not None and word.startswith(prefix)):
            return False
        seen = seen or needs is None or word == needs
    return seen


def texture_references(mesh: Path) -> Iterator[tuple[str, Path, Path]]:
    """The files a mesh file references: (reference as written, candidate, referrer).

    DAE: every ``init_from`` (Pinocchio embeds those of ``<library_images>``; all are
    listed), both as written and stripped of surrounding white space, relative to the
    ``.dae``'s folder as Pinocchio takes them. OBJ: every ``mtllib`` file, and the maps of
    those ``.mtl`` files that exist (relative to the ``.mtl``'s folder).

    Raises:
        UnsafeMeshPath: A DAE with DOCTYPE/ENTITY declarations or malformed XML (the
            viewer would parse it), or a mesh that cannot be read.
    """
    suffix = mesh.suffix.lower()
    if suffix not in (".dae", ".obj"):
        return
    try:
        data = mesh.read_bytes()
    except OSError as exc:
        raise _unreadable(mesh, f"cannot be read ({exc.strerror})") from exc
    if suffix == ".dae":
        yield from _dae_references(mesh, data)
    else:
        text = data.decode("utf-8", "replace")
        for match in _MTLLIB.finditer(text):
            for name in _names(match.group(1)):
                mtl = mesh.parent / name
                yield name, mtl, mesh
                if mtl.suffix.lower() == ".mtl" and _exists(mtl) and os.path.isfile(mtl):
                    yield from _mtl_references(mtl)


def _names(args: str) -> list[str]:
    """The file(s) of an OBJ/MTL statement: the whole argument, and each word of it."""
    words = args.split()
    return list(dict.fromkeys([args.strip(), *words]))


def _mtl_references(mtl: Path) -> Iterator[tuple[str, Path, Path]]:
    try:
        text = mtl.read_bytes()[:MAX_MESH_BYTES].decode("utf-8", "replace")
    except OSError:
        return  # checked (and refused) as a file by the caller's check_file
    for match in _MTL_MAPS.finditer(text):
        args = match.group(2)
        for name in [args.split()[-1], args.strip()]:  # options come first: -s 1 1 1 file
            yield name, mtl.parent / name, mtl


def _dae_references(mesh: Path, data: bytes) -> Iterator[tuple[str, Path, Path]]:
    # Parsed whatever its declared encoding, entities and DTDs off: a check of the UTF-8 text
    # alone would miss a UTF-16 DOCTYPE or init_from that Pinocchio's reader (expat) decodes.
    try:
        root = _xml.parse(data, huge=True)
    except _xml.XmlRefused as exc:
        if exc.kind == "doctype":
            raise _unreadable(
                mesh,
                f"has {exc.problem} (refused: entity expansion is unsafe; XML DOCTYPE and "
                "ENTITY declarations); remove it",
            ) from exc
        raise _unreadable(mesh, f"is {exc.problem}; fix or re-export it") from exc
    if _xml.utf8_view(data) is None:
        raise _unreadable(
            mesh, "is not UTF-8 text (the viewer reads it as UTF-8); re-export it as UTF-8"
        )
    if not isinstance(root.tag, str) or root.tag.rsplit("}", 1)[-1] != "COLLADA":
        raise _unreadable(mesh, "is not a COLLADA document by its content; export it again")
    seen: set[str] = set()
    for el in root.iter():
        if not isinstance(el.tag, str) or "init_from" not in el.tag:
            continue
        for raw in (el.text or "", "".join(el.itertext())):
            for ref in _uri_variants(raw):
                if ref not in seen:
                    seen.add(ref)
                    path = Path(ref)
                    yield raw.strip(), path if path.is_absolute() else mesh.parent / path, mesh


def _uri_variants(raw: str) -> list[str]:
    """An ``init_from`` as Pinocchio takes it (the text as written) and as a URI reader
    would (stripped, percent-decoded, without ``file://``): every one is checked."""
    stripped = raw.strip()
    decoded = unquote(stripped)
    out = [raw, stripped, decoded]
    for text in (stripped, decoded):
        if text.lower().startswith("file://"):
            out.append(text[len("file://") :])
    return [r for r in dict.fromkeys(out) if r]


def _unreadable(mesh: Path, problem: str) -> UnsafeMeshPath:
    return UnsafeMeshPath(
        str(mesh), str(mesh), str(mesh), str(mesh), [], f"mesh {echo_path(mesh)} {problem}"
    )


def check_mesh(
    reference: str,
    candidate: str | Path,
    *,
    referrer: str | Path,
    roots: Sequence[Path],
    urdf: str,
) -> None:
    """Check one mesh file and every texture it references (see the module docstring).

    Raises:
        UnsafeMeshPath: Naming the file that is refused.
    """
    real = check_file(
        reference,
        candidate,
        referrer=referrer,
        roots=roots,
        urdf=urdf,
        what="mesh",
        suffixes=MESH_SUFFIXES,
    )
    if real is None:
        return
    try:
        refs = list(texture_references(Path(candidate)))
    except UnsafeMeshPath as exc:
        raise UnsafeMeshPath(
            urdf, reference, str(real), str(referrer), [str(r) for r in roots], exc.problem
        ) from exc
    for ref, cand, holder in refs:
        kind = "material" if Path(holder).suffix.lower() == ".obj" else "image"
        check_file(ref, cand, referrer=holder, roots=roots, urdf=urdf, what="texture", content=kind)


def check_urdf_meshes(
    urdf: str, root: ET.Element, search_dirs: Sequence[str | Path], roots: Sequence[Path]
) -> None:
    """Check every ``<mesh filename>`` and ``<texture filename>`` of a URDF.

    References are resolved as Pinocchio resolves them (:func:`resolve_reference`);
    one that resolves to nothing is left to Pinocchio (which fails on a missing mesh when
    it builds the geometry, and whatever it finds is checked by
    :func:`check_geometry_model`).

    Args:
        urdf: The URDF (for messages).
        root: Its parsed ``<robot>`` element.
        search_dirs: The package directories, in Pinocchio's search order.
        roots: The allowed roots.

    Raises:
        UnsafeMeshPath: Naming the file that is refused.
    """
    referrer = urdf
    for el in root.iter():
        if el.tag not in ("mesh", "texture"):
            continue
        ref = el.get("filename")
        if not ref:
            continue
        cand = resolve_reference(ref, search_dirs)
        if cand is None:
            continue
        if el.tag == "mesh":
            check_mesh(ref, cand, referrer=referrer, roots=roots, urdf=urdf)
        else:
            check_file(ref, cand, referrer=referrer, roots=roots, urdf=urdf, what="texture")


def _is_primitive(geometry: object) -> bool:
    """A coal shape drawn from its parameters (no file is read for it)."""
    try:
        import coal
    except ImportError:  # pragma: no cover - Pinocchio's wheels ship coal
        return False
    primitives = tuple(
        getattr(coal, n)
        for n in ("Box", "Sphere", "Cylinder", "Capsule", "Cone", "Ellipsoid", "Plane")
        if hasattr(coal, n)
    )
    return isinstance(geometry, (*primitives, coal.Halfspace))


def check_geometry_model(
    geometry: pin.GeometryModel, roots: Sequence[Path], urdf: str = "<urdf text>"
) -> None:
    """Refuse a ``GeometryModel`` whose mesh files or their textures lie outside ``roots``.

    Checks what the viewer will open: every object's ``meshPath`` (except primitives,
    drawn from their parameters), its texture references, and ``meshTexturePath``.

    Raises:
        UnsafeMeshPath: Naming the geometry object's file that is refused.
    """
    for obj in geometry.geometryObjects:
        path = str(obj.meshPath)
        if path and not _is_primitive(obj.geometry):
            if not _exists(path):
                raise UnsafeMeshPath(
                    urdf,
                    path,
                    None,
                    urdf,
                    [str(r) for r in roots],
                    f"mesh of {echo(str(obj.name))}: {echo_path(path)} does not exist",
                )
            check_mesh(path, path, referrer=urdf, roots=roots, urdf=urdf)
        texture = str(getattr(obj, "meshTexturePath", ""))
        if texture:
            check_file(texture, texture, referrer=urdf, roots=roots, urdf=urdf, what="texture")


__all__ = [
    "IMAGE_FORMATS",
    "MAX_MESH_BYTES",
    "MESH_SUFFIXES",
    "allowed_roots",
    "check_file",
    "check_geometry_model",
    "check_mesh",
    "check_urdf_meshes",
    "content_problem",
    "resolve_reference",
    "texture_references",
]
