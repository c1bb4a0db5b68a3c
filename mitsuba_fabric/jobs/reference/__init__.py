"""Reference images, regression checks, error-against-time reports and the stability suite.

* :mod:`.catalog` -- the reference scenes (``scenes/reference/catalog.json``) and where their
  images live (``reference_images/``).
* :mod:`.scene_edit` -- scene XML edits (crop, resolution, tracer settings, planted defects); the
  edited scene loads through the one loader, :class:`mitsuba_fabric.jobs.render.SceneXML`.
* :mod:`.stats` -- the multi-scale (pixel + pooled block) Šidák-corrected Z-test used by the
  regression checks.
* :mod:`.generate` -- ``mitsuba-fabric references``: (re)render every reference.
* :mod:`.regression` -- ``mitsuba-fabric regression``: honest re-renders, planted defects and the
  false-alarm rate.
* :mod:`.convergence` -- ``mitsuba-fabric convergence``: relMSE / FLIP against wall time, tracer
  setting sweeps.
* :mod:`.stability` -- ``mitsuba-fabric stability``: the stiff / extreme input suite.

Everything that renders needs a Mitsuba variant; call ``mitsuba_fabric.set_variant`` first (the
command-line entry points do it). See docs/validation.md.
"""
