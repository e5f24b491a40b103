"""The pure math core: numpy and scipy, no file I/O, no logging set-up (STYLE.md)."""
