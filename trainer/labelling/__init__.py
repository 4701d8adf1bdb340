"""Labelling without a human: oracle teachers and oracle batches; and the clip jobs that render a
batch's segments for the label page."""
