#version 330 core
// World shader, vertex stage. Attribute locations and uniform names are the ones
// pyrender's renderer binds (it passes the *_LOC defines).
layout(location = 0) in vec3 position;
#ifdef NORMAL_LOC
layout(location = NORMAL_LOC) in vec3 normal;
#endif
#ifdef TEXCOORD_0_LOC
layout(location = TEXCOORD_0_LOC) in vec2 texcoord_0;
#endif
#ifdef TEXCOORD_1_LOC
layout(location = TEXCOORD_1_LOC) in vec2 texcoord_1;
#endif
#ifdef COLOR_0_LOC
// (class id / 255, roughness, wet darkening, paint flag)
layout(location = COLOR_0_LOC) in vec4 color_0;
#endif
layout(location = INST_M_LOC) in mat4 inst_m;

uniform mat4 M;
uniform mat4 V;
uniform mat4 P;

out vec3 frag_position;
out vec3 frag_normal;
out vec2 uv_0;
out vec2 uv_1;
flat out vec4 surface;
// 1.0 where this vertex is a lamp its vehicle has switched on
flat out float lamp_on;
// the actor's own paint (linear RGB), when its pose carries one (paint_on 1.0)
flat out vec3 paint_rgb;
flat out float paint_on;
// the label pass runs first and leaves its depth for this pass (tested with <=), so both
// must compute positions bit for bit alike
invariant gl_Position;

void main()
{
    // An actor's pose carries its instance id and lamp bits in its bottom row (see
    // simdata.render): read them, then restore the rigid transform.
    mat4 pose = inst_m;
    int lamps = int(pose[1][3] + 0.5);
    int paint_code = int(pose[2][3] + 0.5);  // 0: none, else 1 + sRGB packed as 0xRRGGBB
    pose[0][3] = 0.0;
    pose[1][3] = 0.0;
    pose[2][3] = 0.0;
    mat4 model = M * pose;
    vec4 world = model * vec4(position, 1.0);
    gl_Position = P * (V * world);
    frag_position = world.xyz;
#ifdef NORMAL_LOC
    // our models are rigid (rotation + translation), so the upper 3x3 rotates normals
    frag_normal = mat3(model) * normal;
#else
    frag_normal = vec3(0.0, 0.0, 1.0);
#endif
#ifdef TEXCOORD_0_LOC
    uv_0 = texcoord_0;
#else
    uv_0 = vec2(0.0);
#endif
#ifdef TEXCOORD_1_LOC
    uv_1 = texcoord_1;
#else
    uv_1 = vec2(0.0);
#endif
#ifdef COLOR_0_LOC
    surface = color_0;
#else
    surface = vec4(0.0, 0.8, 0.0, 1.0);
#endif
    paint_on = paint_code > 0 ? 1.0 : 0.0;
    int srgb = max(paint_code - 1, 0);
    paint_rgb = pow(vec3((srgb >> 16) & 255, (srgb >> 8) & 255, srgb & 255) / 255.0, vec3(2.2));
    // surface.a: 1 paint, 2 head lamp (lamp bit 1), 3 tail lamp (lamp bit 2)
    int part = int(surface.a + 0.5);
    lamp_on = (part == 2 && (lamps & 1) != 0) || (part == 3 && (lamps & 2) != 0) ? 1.0 : 0.0;
}
