#version 330 core
// Label pass, vertex stage: the class id comes from the first vertex colour channel when
// the mesh has one (merged static world), else from the node's uniform colour.
layout(location = 0) in vec3 position;
#ifdef COLOR_0_LOC
layout(location = COLOR_0_LOC) in vec4 color_0;
#endif
layout(location = INST_M_LOC) in mat4 inst_m;

uniform mat4 P;
uniform mat4 V;
uniform mat4 M;
uniform vec3 color;
flat out vec3 label;
invariant gl_Position;  // the colour pass reuses this pass's depth (see mesh.vert)

void main()
{
    mat4 model = M * inst_m;
    vec4 world = model * vec4(position, 1.0);
    gl_Position = P * (V * world);
#ifdef COLOR_0_LOC
    label = vec3(color_0.r);
#else
    label = color;
#endif
}
