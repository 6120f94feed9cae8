#version 430
// An independent port of the depth deinterleaving pass shared by nvpro-samples/gl_ssao
// (hbao_deinterleave.frag.glsl) and HBAO+ (DeinterleaveDepth_PS.hlsl, USE_GATHER4): drawn at
// quarter resolution, once with offset (0.5, 0.5) for layers 0-7 and once with (0.5, 2.5) for
// layers 8-15; layer 4 * oy + ox holds full-res texel (4 qx + ox, 4 qy + oy), gathered two by two
// at the texel corner (4 q + offset + 0.5) / full resolution, clamp-to-edge.
layout(binding = 0) uniform sampler2D u_depth;
uniform vec4 u_info;                       // xy: offset, zw: 1 / full resolution
layout(location = 0) out float o_layer[8];

void main()
{
    vec2 uv = (floor(gl_FragCoord.xy) * 4.0 + u_info.xy + 0.5) * u_info.zw;
    vec4 g0 = textureGather(u_depth, uv, 0);
    vec4 g1 = textureGatherOffset(u_depth, uv, ivec2(2, 0), 0);
    // gather order: x = (0, 1), y = (1, 1), z = (1, 0), w = (0, 0) relative to the lower corner
    o_layer[0] = g0.w; o_layer[1] = g0.z; o_layer[2] = g1.w; o_layer[3] = g1.z;
    o_layer[4] = g0.x; o_layer[5] = g0.y; o_layer[6] = g1.x; o_layer[7] = g1.y;
}
