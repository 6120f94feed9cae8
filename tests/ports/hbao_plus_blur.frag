#version 430
// An independent port of HBAO+ 4.0's blur (Blur_Common.hlsl with BlurX_PS.hlsl / BlurY_PS.hlsl,
// GFSDK_SSAO_BLUR_RADIUS_4: KERNEL_RADIUS 4, USE_ADAPTIVE_SAMPLING, USE_DEPTH_SLOPE, no sharpness
// profile), written from its public source. D3D frame (row 0 at the top, as in hbao_plus_*.frag).
// Per side of the centre: R = 1 and R = 2 point-sampled, then one bilinear tap at R + 0.5 = 3.5
// weighted as R = 3 (the mean of texels 3 and 4, what a bilinear fetch at that offset returns);
// each tap's depth is moved along the slope of the first neighbour, z - (z_1 - z_c) R, and weighed
// exp2(-R^2 BlurFalloff - ((z - z_c) Sharpness)^2), BlurSigma = (KERNEL_RADIUS + 1) / 2; the centre
// weighs 1. u_pass 0 (BlurX) writes (AO, z_c); u_pass 1 (BlurY) writes pow(saturate(AO), PowExponent).
// VARIANT_NO_DEPTH_SLOPE and VARIANT_POINT_TAPS (R = 3 and 4 point-sampled) switch HBAO+'s two
// departures from a plain cross bilateral blur off, to measure each one's share.
// ENABLE_SHARPNESS_PROFILE: GetSharpness's ramp of the sharpness in the centre's depth, from
// u_sharpness0 at u_view_depth0 to u_sharpness at u_view_depth1 (SetBlurConstants' four constants).
layout(binding = 0) uniform sampler2D u_aoz;     // (AO, z), read with texelFetch, clamped to the edge
uniform float u_sharpness;
uniform float u_sharpness0;
uniform float u_view_depth0;
uniform float u_view_depth1;
uniform float u_pow_exponent;
uniform int u_pass;
layout(location = 0) out vec4 o_color;

const float KERNEL_RADIUS = 4.0;

vec2 fetch(ivec2 p)
{
    return texelFetch(u_aoz, clamp(p, ivec2(0), textureSize(u_aoz, 0) - ivec2(1)), 0).xy;
}

float sharpness_at(float zc)
{
#ifdef ENABLE_SHARPNESS_PROFILE
    float f = clamp((zc - u_view_depth0) / (u_view_depth1 - u_view_depth0), 0.0, 1.0);
    return mix(u_sharpness0, u_sharpness, f);
#else
    return u_sharpness;
#endif
}

void accumulate(vec2 aoz, float r, float slope, float zc, inout float total, inout float wsum)
{
    const float sigma = (KERNEL_RADIUS + 1.0) * 0.5;
    const float falloff = 1.0 / (2.0 * sigma * sigma);
#ifdef VARIANT_NO_DEPTH_SLOPE
    slope = 0.0;
#endif
    float dz = ((aoz.y - slope * r) - zc) * sharpness_at(zc);
    float w = exp2(-r * r * falloff - dz * dz);
    total += w * aoz.x;
    wsum += w;
}

void side(ivec2 c, ivec2 d, float zc, inout float total, inout float wsum)
{
    vec2 a1 = fetch(c + d);
    float slope = a1.y - zc;
    accumulate(a1, 1.0, slope, zc, total, wsum);
    accumulate(fetch(c + 2 * d), 2.0, slope, zc, total, wsum);
#ifdef VARIANT_POINT_TAPS
    accumulate(fetch(c + 3 * d), 3.0, slope, zc, total, wsum);
    accumulate(fetch(c + 4 * d), 4.0, slope, zc, total, wsum);
#else
    accumulate(0.5 * (fetch(c + 3 * d) + fetch(c + 4 * d)), 3.0, slope, zc, total, wsum);
#endif
}

void main()
{
    ivec2 c = ivec2(gl_FragCoord.xy);
    ivec2 d = u_pass == 0 ? ivec2(1, 0) : ivec2(0, 1);
    vec2 centre = fetch(c);
    float total = centre.x;
    float wsum = 1.0;
    side(c, d, centre.y, total, wsum);
    side(c, -d, centre.y, total, wsum);
    float ao = total / wsum;
    o_color = u_pass == 0 ? vec4(ao, centre.y, 0.0, 0.0) : vec4(pow(clamp(ao, 0.0, 1.0), u_pow_exponent));
}
