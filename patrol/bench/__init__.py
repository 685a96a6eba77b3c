"""Benchmarks: the paper's Table 1 and Figure 9, scale and mTSPLib runs against OR-Tools routing."""
