#version 330 core
// Label pass, fragment stage: flat, exact class ids.
flat in vec3 label;
out vec4 frag_color;

void main()
{
    frag_color = vec4(label, 1.0);
}
