"""The kernels: the per-batch loops of the deformer and the bake, each written twice, in
numpy and for numba (an optional extra), with the same results.

One module per kernel, holding its numpy body (``numpy_body``), its numba body
(``numba_body``) and the one function callers call, which runs the numba body when
:func:`usdhand.kernels.backend.available` says so and the numpy one otherwise (in
:mod:`~usdhand.kernels.posing`, ``<kernel>_numpy`` and ``<kernel>_numba``):

- :mod:`~usdhand.kernels.posing`: the skeleton's bones (:func:`posed_bones`), the sweep keys
  (:func:`posed_keys`) and the slerp of the orientation curves (:func:`slerp_basis`) for a
  batch of frames (three kernels in one module: their numba bodies share compiled helpers,
  and numba's cache of a body notices changes of its own file only);
- :mod:`~usdhand.kernels.sampled_rotations`: the sweeps' orientation curves at their sample
  parameters;
- :mod:`~usdhand.kernels.sparse_dense`: the sweep blend's sparse-dense product;
- :mod:`~usdhand.kernels.fold_rule` (:func:`fold`): the self-intersection rule at the joint
  planes;
- :mod:`~usdhand.kernels.volume_level` (:func:`widen`): one level of the volume stage;
- :mod:`~usdhand.kernels.vertex_normals` (:func:`unit_normals`): the bake's normals.

:mod:`~usdhand.kernels.backend` decides which body runs (``USDHAND_NUMBA``) and compiles the
numba bodies on first use.
Arrays travel in small named tuples (a kernel's constants in one, a batch's inputs in
another); only a kernel's own function calls its numba body. The package uses numpy, scipy
and :mod:`usdhand.geometry`'s pure helpers (rotations, kinematics, falloff), nothing above.
"""
