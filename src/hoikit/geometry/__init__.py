"""Pure, batched, differentiable geometry: rotations, rigid transforms, point-set alignment
(Kabsch / Umeyama), cameras, mesh operations, SDF
queries (:class:`~hoikit.geometry.sdf.MeshSDF`) and SDF meshing (:mod:`~hoikit.geometry.isosurface`)."""

from .alignment import Alignment, kabsch_umeyama, orthogonal_procrustes
from .camera import crop_intrinsics, intrinsics_from_fov, project, unproject
from .mesh import (
    edge_face_counts,
    face_areas,
    face_normals,
    is_watertight,
    mesh_edges,
    sample_surface,
    self_intersections,
    uniform_laplacian,
    vertex_normals,
)
from .isosurface import IsoSurface, grid_points, marching_cubes_coarse_to_fine, marching_cubes_dense
from .optim import levenberg_marquardt
from .rotations import (
    EULER_ORDERS,
    axis_angle_to_matrix,
    axis_angle_to_quaternion,
    cube_rotations,
    euler_to_matrix,
    matrix_to_axis_angle,
    matrix_to_euler,
    matrix_to_quaternion,
    matrix_to_rotation_6d,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
    rotation_6d_to_matrix,
    skew,
)
from .transforms import compose_transforms, invert_transform, make_transform, transform_points, unit

__all__ = [
    "Alignment", "kabsch_umeyama", "orthogonal_procrustes",
    "axis_angle_to_matrix", "cube_rotations", "EULER_ORDERS", "euler_to_matrix", "matrix_to_euler",
    "axis_angle_to_quaternion", "matrix_to_axis_angle", "matrix_to_quaternion",
    "matrix_to_rotation_6d", "quaternion_to_axis_angle", "quaternion_to_matrix", "rotation_6d_to_matrix", "skew",
    "compose_transforms", "invert_transform", "make_transform", "transform_points", "unit",
    "crop_intrinsics", "intrinsics_from_fov", "project", "unproject",
    "edge_face_counts", "face_areas", "face_normals", "is_watertight", "mesh_edges", "sample_surface",
    "self_intersections", "uniform_laplacian", "vertex_normals",
    "levenberg_marquardt",
    "IsoSurface", "grid_points", "marching_cubes_coarse_to_fine", "marching_cubes_dense",
]
