"""Depsgraph traversal: every visible object instance once, into meshes and lights of one core.Scene.

Steps of :func:`export_scene`: the camera (:mod:`.camera`), then each entry
of ``depsgraph.object_instances`` (visibility, instances, lights, meshes
read once and shared), then curves and text without an evaluated mesh,
then the world (:mod:`.world`).  What is left out and why: docs/export.md.
"""

from __future__ import annotations

from ... import core
from .camera import camera_from_view, export_camera, render_resolution
from .common import ExportError, check_matrix, matrix
from .light import export_light
from .material import MaterialTable
from .mesh import CONVERTIBLE_TYPES, export_mesh, instance_of, slot_materials, transform_kind
from .world import scene_environment, scene_settings

__all__ = ["export_scene", "export_light_names", "write_scene_file", "render_hidden_objects"]


def render_hidden_objects(scene):
    """Pointers of the objects that a final render leaves out for collection-level ``hide_render``.

    Needed for viewport depsgraphs only (a render depsgraph does not contain
    them): an object is hidden when every collection of the scene that holds
    it has ``hide_render`` itself or on a parent collection.  Collections
    excluded from the view layer need no check here: they are not in the
    depsgraph at all.  Walks Collection datablocks, not the view layer's
    layer collections, which are not safe to read while the engine declares
    its passes.
    """
    shown, hidden = set(), set()

    def walk(collection, hidden_above):
        off = hidden_above or collection.hide_render
        target = hidden if off else shown
        for ob in collection.objects:
            target.add(ob.original.as_pointer())
        for child in collection.children:
            walk(child, off)

    walk(scene.collection, False)
    return hidden - shown


def export_light_names(scene, view_layer=None):
    """Names that :func:`export_scene` gives the lights of a final render of ``scene``.

    For the engine's shadow passes, which are declared before a depsgraph
    exists: the scene's light objects that are not hidden from renders
    (object or collection), in ``scene.objects`` order; instanced lights are
    not listed.  ``view_layer`` is accepted for the engine's call and unused.
    """
    del view_layer
    hidden = render_hidden_objects(scene)
    return [ob.name for ob in scene.objects
            if ob.type == "LIGHT" and not ob.hide_render and ob.original.as_pointer() not in hidden]


class _Traversal:
    """The state of one export: what has been read, named and left out so far."""

    def __init__(self, depsgraph, *, viewport, normals, warnings, mesh_cache=None):
        self.depsgraph = depsgraph
        self.mesh_cache = mesh_cache  # get/put of the core meshes of an earlier export (the viewport's)
        self.viewport = viewport
        self.hidden = render_hidden_objects(depsgraph.scene) if viewport else set()
        self.normals = normals
        self.warn = warnings
        self.materials = MaterialTable(warnings, depsgraph)
        self.meshes, self.lights = [], []
        self.cache = {}          # (mesh key, slot ids) -> core.Mesh read once, shared by its instances
        self.empty = {}          # Blender object name -> core name, for objects without triangles
        self.instancers = set()  # names of objects that produced instances
        self.convert_later = []  # (original object, name) of curves etc. without a mesh instance yet
        self._names = {}

    def unique(self, base_name):
        """``base_name``, or ``base_name.k`` when k objects already have it."""
        k = self._names.get(base_name, 0)
        self._names[base_name] = k + 1
        return base_name if k == 0 else f"{base_name}.{k}"

    def _is_hidden(self, ob):
        orig = ob.original
        return orig.hide_render or orig.as_pointer() in self.hidden

    def _left_out(self, ob, parent):
        """Whether a viewport depsgraph's instance is one that a final render leaves out."""
        if not self.viewport:
            return False
        # Collection-level hiding applies to the scene's own objects; an instanced
        # collection is often kept out of the scene or hidden on purpose.
        if parent is None:
            return self._is_hidden(ob)
        return ob.original.hide_render or self._is_hidden(parent)

    def visit(self, inst):
        """One ``depsgraph.object_instances`` entry: a light, a mesh, or a curve to convert later."""
        if not inst.show_self:
            return
        ob = inst.object
        parent = inst.parent if inst.is_instance else None
        if parent is not None:
            self.instancers.add(parent.name)
        if self._left_out(ob, parent):
            return
        # Curves, text, surfaces and metaballs come as an instance of their own
        # evaluated mesh (parent = the object itself): name it like the object.
        own = parent is None or parent.original == ob.original
        base_name = ob.name if own else f"{parent.name}/{ob.name}"
        if ob.type == "LIGHT":
            self.lights.append(export_light(ob, matrix(inst.matrix_world), name=self.unique(base_name),
                                            warnings=self.warn))
        elif ob.type in CONVERTIBLE_TYPES and parent is None:
            # Blender 3.0+ yields the evaluated mesh of these as an instance of the
            # object itself; convert them here only if no such instance follows.
            self.convert_later.append((ob.original, base_name))
        elif ob.type == "MESH":
            self._mesh(ob, matrix(inst.matrix_world), self.unique(base_name))

    def _mesh(self, ob, m, name):
        """A mesh instance: read once per (mesh, slots), shared by later instances with their transform."""
        kind = self._transform_kind(name, m)
        if kind == "zero":
            return
        data = ob.data
        slot_ids = tuple(self.materials.index(mat) for mat in slot_materials(ob, data))
        # Shared meshes (instances, linked duplicates) are read once; the sizes in
        # the key guard against a pointer reused by another (freed) mesh.  A mesh
        # exported in world space (flat, tiny scale) is neither cached nor shared.
        uv = self._uv(slot_ids)
        key = (data.as_pointer(), len(data.vertices), len(data.polygons), slot_ids, uv)
        kept = None if self.mesh_cache is None else self.mesh_cache.get(ob, m, name, slot_ids, uv, self.normals)
        if kept is not None:
            self.meshes.append(kept)
            if kind == "plain":
                self.cache.setdefault(key, kept)
            return
        base = self.cache.get(key) if kind == "plain" else None
        if base is not None:
            mesh = instance_of(base, m, name)
        else:
            mesh = export_mesh(ob, matrix_world=m, slot_ids=slot_ids, name=name, normals=self.normals, uv=uv,
                               warnings=self.warn)
            if mesh is None:
                self.empty.setdefault(ob.name, name)
                return
            if kind == "plain":
                self.cache[key] = mesh
        if self.mesh_cache is not None:
            self.mesh_cache.put(ob, m, name, slot_ids, uv, self.normals, mesh, kind)
        self.meshes.append(mesh)

    def _uv(self, slot_ids):
        """The UV map to read for a mesh with these materials: None without textures, "" = active."""
        if not self.materials.textured(slot_ids):
            return None
        return self.materials.uv_map(slot_ids) or ""

    def _transform_kind(self, name, m):
        """:func:`.mesh.transform_kind` of an object's world matrix; warns for the ones not rendered as is."""
        label = f"Object {name!r}"
        check_matrix(label, m)
        kind = transform_kind(m)
        if kind == "zero":
            self.warn.append(f"{label}: zero scale, left out")
        elif kind == "flat":
            self.warn.append(f"{label}: its scale is zero on one axis; rendered flat (normals from its "
                             "world-space faces), and as it is no longer a closed mesh, shadow volumes cast it "
                             "as a two-sided surface")
        return kind

    def convert_remaining(self):
        """Curves, surfaces, text and metaballs that came with no evaluated-mesh instance."""
        for original, base_name in self.convert_later:
            if original.name in self.instancers:
                continue
            name = self.unique(base_name)
            ob = original.evaluated_get(self.depsgraph)
            m = matrix(ob.matrix_world)
            if self._transform_kind(name, m) == "zero":
                continue
            slot_ids = tuple(self.materials.index(mat) for mat in slot_materials(ob, None))
            mesh = export_mesh(ob, matrix_world=m, slot_ids=slot_ids, name=name, normals=self.normals,
                               uv=self._uv(slot_ids), warnings=self.warn)
            if mesh is None:
                self.empty.setdefault(original.name, name)
            else:
                self.meshes.append(mesh)

    def check_result(self):
        """Warn about faceless objects and a scene without lights; refuse a scene with nothing to render."""
        for ob_name, name in self.empty.items():
            if ob_name not in self.instancers:
                self.warn.append(f"Object {name!r}: the mesh has no faces, left out")
        if not self.meshes:
            empty = list(self.empty.values())
            raise ExportError(
                "Scene: nothing to render; no visible object has faces"
                + (f" ({', '.join(repr(n) for n in empty[:5])} have none)" if empty else "")
                + "; add a mesh with faces or make one visible in renders"
            )
        if not self.lights:
            self.warn.append("Scene: no lights; only the ambient term C_A alpha_a lights the scene")


def _scene_camera(depsgraph, scene, camera_object, resolution, view, warnings):
    """The core.Camera of a viewport's ``view``, or of ``camera_object`` (the scene's camera if None)."""
    if view is not None:
        view_matrix, projection_matrix, width, height = view
        return camera_from_view(view_matrix, projection_matrix, int(width), int(height))
    width, height = resolution if resolution is not None else render_resolution(scene)
    cam = camera_object if camera_object is not None else scene.camera
    cam_eval = cam.evaluated_get(depsgraph) if cam is not None else None
    return export_camera(cam_eval, int(width), int(height),
                         pixel_aspect=(scene.render.pixel_aspect_x, scene.render.pixel_aspect_y),
                         warnings=warnings)


def export_scene(depsgraph, *, camera_object=None, resolution=None, view=None, progress=None, warnings=None,
                 normals="auto", final_visibility=None, mesh_cache=None):
    """The :class:`core.Scene` of an evaluated depsgraph.

    Parameters
    ----------
    depsgraph : bpy.types.Depsgraph
        A render depsgraph (RenderEngine.render) or a viewport one
        (``context.evaluated_depsgraph_get()``).
    camera_object : bpy.types.Object, optional
        The camera to render through; the scene's camera if None.
    resolution : (int, int), optional
        (width, height); the scene's render resolution times its percentage if None.
    view : (view_matrix, projection_matrix, width, height), optional
        A viewport's view instead of a camera (see :func:`.camera.camera_from_view`).
    progress : callable(fraction, message), optional
        Called as objects are read; it may raise ``core.Cancelled``.
    warnings : list, optional
        Receives a message (str) for each problem that still leaves a scene.
    normals : "auto", "corner" or "none"
        See :func:`.mesh.read_mesh_arrays`.
    final_visibility : bool, optional
        Leave out what a final render leaves out (``hide_render`` of objects,
        instancers and collections) also from a viewport depsgraph.  Default:
        True without ``view`` (Compare, Export), False with it: the
        viewport's Rendered mode shows what the viewport shows, as Blender's
        own engines do.  A render depsgraph has left these out already.
    mesh_cache : optional
        The viewport's cache of earlier exports' meshes
        (:class:`addon.engine.viewport.MeshCache`): ``get(ob, matrix, name,
        slot_ids, uv, normals)`` returns a core.Mesh to use instead of
        reading the object, or None; ``put(..., mesh, kind)`` is told each
        mesh read.

    Returns
    -------
    core.Scene

    Raises
    ------
    ExportError
        No camera, a value core refuses (named by its Blender property), a
        non-finite vertex or transform, nothing with triangles to render.
    """
    scene = depsgraph.scene_eval
    warn = warnings if warnings is not None else []
    camera = _scene_camera(depsgraph, scene, camera_object, resolution, view, warn)
    if final_visibility is None:
        final_visibility = view is None
    traversal = _Traversal(depsgraph, viewport=depsgraph.mode == "VIEWPORT" and final_visibility,
                           normals=normals, warnings=warn, mesh_cache=mesh_cache)
    total = max(1, len(depsgraph.ids))
    for count, inst in enumerate(depsgraph.object_instances):
        if progress is not None and count % 64 == 0:
            progress(min(count / total, 1.0), f"Exporting {inst.object.name}")
        traversal.visit(inst)
    traversal.convert_remaining()
    traversal.check_result()
    ambient, depth_cue = scene_settings(scene)
    environment, ambient_source = scene_environment(scene, warn)
    if progress is not None:
        progress(1.0, "Exported")
    return core.Scene(traversal.meshes, traversal.materials.materials, traversal.lights, camera,
                      ambient=ambient, depth_cue=depth_cue, environment=environment, ambient_source=ambient_source)


def write_scene_file(depsgraph, path, **kwargs):
    """Export the depsgraph's scene and write it as a core scene file (.npz).

    ``python -m core render FILE.npz`` renders the file without Blender.
    Keyword arguments go to :func:`export_scene`.  Returns the core.Scene.
    """
    scene = export_scene(depsgraph, **kwargs)
    core.save_scene(scene, path)
    return scene
