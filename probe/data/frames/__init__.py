"""Image frames of OGBench's visual datasets: their layout checks, memory maps, compact loader and augmentation."""
