"""The project's benchmarks (``make bench``); they import the library, never the reverse."""
