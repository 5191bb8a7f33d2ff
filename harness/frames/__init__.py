"""The Mitsuba side: the backend, the G-buffer and reference renders, scene files, analytic frames, the reference cache and its Dask renders."""
