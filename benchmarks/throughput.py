"""Throughput table of granusph (particle-steps/s, ns per particle-step, peak memory)
against particle count, dimension and thread count; also written as JSON.

Run: python3 benchmarks/throughput.py [--quick] [--output FILE]
"""

from granusph.benchmark import main

if __name__ == "__main__":
    main()
