"""The procedural sample hand (no file, download or pxr): the signed distance model
(:mod:`~usdhand.samplehand.sdf`, :mod:`~usdhand.samplehand.shape`), its polygonisation
(:mod:`~usdhand.samplehand.tets`), the remesher (:mod:`~usdhand.samplehand.remesh`) and
:func:`usdhand.samplehand.hand.make_sample_hand`."""
