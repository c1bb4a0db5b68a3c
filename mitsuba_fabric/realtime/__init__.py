"""Real-time port of the fabric model: GLSL generated from a loaded scene (sphere-traced yarn
field, direct-light shading), a headless OpenGL renderer and a WebGL2 viewer. See docs/realtime.md."""
