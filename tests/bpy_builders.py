"""Scene builders for the bpy tests: materials from a node-building function, UV-mapped quads."""
import bpy


def material(name, build):
    """A material whose Surface is the socket build(node_tree) returns (its nodes cleared first)."""
    m = bpy.data.materials.new(name)
    nt = m.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(build(nt), out.inputs["Surface"])
    return m


def quad(sc, name, corners, mat, uvs=((0, 0), (1, 0), (1, 1), (0, 1))):
    """A one-face mesh object through four corners, with a UV map and one material, in scene sc."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(corners, [], [(0, 1, 2, 3)])
    layer = me.uv_layers.new(name="UVMap")
    for loop, co in zip(me.loops, uvs):
        layer.data[loop.index].uv = co
    me.materials.append(mat)
    ob = bpy.data.objects.new(name, me)
    sc.collection.objects.link(ob)
    return ob
