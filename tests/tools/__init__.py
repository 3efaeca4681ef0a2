"""Test tools: a stand-in browser, synthetic event streams and board images, the docs' screenshots.

They serve the tests, the benchmarks and the docs, not a user's run, so they do not ship in the
package. Tests import them as `tools.*` (pytest puts tests/ on the path)."""
