#version 330 core
// Label pass, vertex stage: the class id comes from the first vertex colour channel when
// the mesh has one (merged static world), else from the node's uniform colour. The
// instance id (0 for the static world) is an actor pose's bottom-left element and goes to
// the green (high byte) and blue (low byte) channels.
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
    mat4 pose = inst_m;
    int instance = int(pose[0][3] + 0.5);
    pose[0][3] = 0.0;
    pose[1][3] = 0.0;
    pose[2][3] = 0.0;
    mat4 model = M * pose;
    vec4 world = model * vec4(position, 1.0);
    gl_Position = P * (V * world);
#ifdef COLOR_0_LOC
    float cls = color_0.r;
#else
    float cls = color.r;
#endif
    label = vec3(cls, float(instance / 256) / 255.0, float(instance % 256) / 255.0);
}
