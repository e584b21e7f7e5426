"""Tests of the object-model format."""
