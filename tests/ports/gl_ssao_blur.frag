#version 430
// An independent port of nvpro-samples/gl_ssao's hbao_blur.frag.glsl (its cross bilateral blur of
// the (AO, z) pairs the AO pass writes with AO_BLUR 1), written from its public source: one
// direction per draw (u_inv_res_dir = (1/W, 0), then (0, 1/H)), KERNEL_RADIUS 3 taps each side,
// BlurSigma = KERNEL_RADIUS * 0.5, BlurFalloff = 1 / (2 BlurSigma^2), per tap
// w = exp2(-r^2 BlurFalloff - ((z - z_centre) Sharpness)^2), the centre with weight 1, the source
// read with texture() at pixel centres, clamp-to-edge. The X pass writes (AO, z_centre) for the Y
// pass; the Y pass writes the AO.
in vec2 v_uv;
layout(binding = 0) uniform sampler2D u_source;   // (AO, z)
uniform float u_sharpness;
uniform vec2 u_inv_res_dir;
layout(location = 0) out vec4 o_color;

const float KERNEL_RADIUS = 3.0;

float tap(vec2 uv, float r, float centre_z, inout float w_total)
{
    vec2 aoz = texture(u_source, uv).xy;
    const float sigma = KERNEL_RADIUS * 0.5;
    const float falloff = 1.0 / (2.0 * sigma * sigma);
    float dz = (aoz.y - centre_z) * u_sharpness;
    float w = exp2(-r * r * falloff - dz * dz);
    w_total += w;
    return aoz.x * w;
}

void main()
{
    vec2 aoz = texture(u_source, v_uv).xy;
    float c_total = aoz.x;
    float w_total = 1.0;
    for (float r = 1.0; r <= KERNEL_RADIUS; r += 1.0)
        c_total += tap(v_uv + u_inv_res_dir * r, r, aoz.y, w_total);
    for (float r = 1.0; r <= KERNEL_RADIUS; r += 1.0)
        c_total += tap(v_uv - u_inv_res_dir * r, r, aoz.y, w_total);
    o_color = vec4(c_total / w_total, aoz.y, 0.0, 0.0);
}
