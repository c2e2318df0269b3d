"""Re-identification workflow: the identification experiments on the twin or
the bench (:mod:`~tvcfdi.identification.experiments`) and ``tvcfdi identify``
(:mod:`~tvcfdi.identification.command`): logs -> estimators
(:mod:`codegen.identify`) -> a parameter file the generator takes."""
