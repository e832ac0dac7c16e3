"""Throughput table of granusph (particle-steps/s, ns per particle-step, peak memory)
against particle count, dimension and thread count; the scaling of the large cases,
two threads against one, with the machine's compute and memory probes; the
speed-against-error table of the 2D column. All written also as JSON.

Run: python3 benchmarks/throughput.py [--quick] [--output FILE]
"""

from granusph.benchmark import main

if __name__ == "__main__":
    main()
