"""The analysis of a run as named stages, in the order the pipeline runs them
(sphbench.analysis.pipeline): each takes what the stages before it found and returns a small
result that owns its part of the JSON (``json``) and its lines of the summary
(``summary_lines``, read from the JSON, so the text and the JSON never disagree).

1. ``indexing``: cycle numbers, pieces, the double-trigger rule, and the displaced passages;
2. ``timebase``: the counter's ticks in the PPS's seconds (the DS3231's without one);
3. ``chronometry``: T* and e_i of the whole run;
4. ``segments``: a sweep's or a position program's segments, and the steady part that the
   rate trend and the stability describe;
5. ``uncertainty``: the stability, the noise model and the uncertainties of T* and the trend;
6. ``thermal``: the rate against the lab's temperature, the corrected T* and e_i;
7. ``points``: each segment's T* and its uncertainty, the isochronism, the positions table;
8. ``notes``: the run's own facts and every note the stages made, in order.
"""
