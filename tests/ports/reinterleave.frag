#version 430
// An independent port of the reinterleaving pass of nvpro-samples/gl_ssao
// (hbao_reinterleave.frag.glsl) and HBAO+ (ReinterleaveAO_PS.hlsl, USE_INTEGER_MATH): full-res
// pixel p reads layer 4 (p.y & 3) + (p.x & 3) at texel p >> 2. HBAO+ (without its blur) applies
// pow(saturate(AO), PowExponent) here; gl_ssao has already applied it (u_pow_exponent = 1).
layout(binding = 0) uniform sampler2DArray u_layers;
uniform float u_pow_exponent;
layout(location = 0) out vec4 o_ao;

void main()
{
    ivec2 full = ivec2(gl_FragCoord.xy);
    ivec2 off = full & 3;
    float a = texelFetch(u_layers, ivec3(full >> 2, off.y * 4 + off.x), 0).x;
    o_ao = vec4(pow(clamp(a, 0.0, 1.0), u_pow_exponent));
}
