#version 430
// One triangle covering the viewport; v_uv is (x + 0.5) / W, (y + 0.5) / H at fragment centres
// (interpolated, as the hosts' full-screen passes do).
out vec2 v_uv;
void main()
{
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1)) * 4.0 - 1.0;
    gl_Position = vec4(corner, 0.0, 1.0);
    v_uv = corner * 0.5 + 0.5;
}
