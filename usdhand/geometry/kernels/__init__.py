"""The kernels: the per-batch loops of the deformer and the bake, each written twice, in
numpy and for numba (an optional extra), with the same results.

One module per kernel, holding its numpy body (``numpy_body``), its numba body
(``numba_body``) and the one function callers call, which runs the numba body when
:func:`.backend.available` says so and the numpy one otherwise (in :mod:`.posing`,
``<kernel>_numpy`` and ``<kernel>_numba``):

- :mod:`.posing`: the skeleton's bones (:func:`posed_bones`), the sweep keys
  (:func:`posed_keys`) and the slerp of the orientation curves (:func:`slerp_basis`) for a
  batch of frames (three kernels in one module: their numba bodies share compiled helpers,
  and numba's cache of a body notices changes of its own file only);
- :mod:`.sampled_rotations`: the sweeps' orientation curves at their sample parameters;
- :mod:`.sparse_dense`: the sweep blend's sparse-dense product;
- :mod:`.fold_rule` (:func:`fold`): the self-intersection rule at the joint planes;
- :mod:`.bone_volume` (:func:`restore`): the volume stage's per-bone solve;
- :mod:`.vertex_normals` (:func:`unit_normals`): the bake's normals.

:mod:`.backend` decides which body runs (``USDHAND_NUMBA``) and compiles the numba bodies on
first use. Arrays travel in small named tuples (a kernel's constants in one, a batch's inputs
in another); only a kernel's own function calls its numba body. The package uses numpy, scipy
and geometry's primitives (:mod:`~usdhand.geometry.rotations`,
:mod:`~usdhand.geometry.kinematics`, :mod:`~usdhand.geometry.falloff`), nothing above.
"""
